//! A global allocator that passes every allocation to the system allocator after calling a
//! `record` hook: the allocation tests share it, each with its own rule for what counts (one
//! thread while it is being watched, or the whole process of a harness-free binary).

use std::alloc::{GlobalAlloc, Layout, System};

/// Counts through `record` (a plain function, so that the allocator can be a `static`).
pub struct Counting {
    pub record: fn(),
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        (self.record)();
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        (self.record)();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}
