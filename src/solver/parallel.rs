//! The multi-threaded linearization: the steps of the horizon shared out, one at a time from
//! a counter (from the last step down), between the caller and threads started once per
//! solver, each thread with its own dynamics workspace (the generated functions' work arrays
//! belong to their caller). The caller first runs what is not shared out by step (the tasks'
//! derivatives, with the tasks' own workspaces; the lowest task's multipliers, a backward
//! sweep over the steps' Jacobians that waits for each step to be done and runs unclaimed
//! steps itself while it waits) while the other threads start on the steps.
//!
//! Why not a thread-pool crate: a fork-join from a thread outside rayon's pool pushes its job
//! through a segmented injector queue that allocates a block every 63 jobs (measured: 159
//! allocations in 10,000 fork-joins), and an iteration must allocate nothing. Here a fork-join
//! is a mutex, two condition variables, an atomic job counter and an atomic step counter: no
//! allocation.
//!
//! Why a counter rather than fixed chunks: a parked thread takes long to wake on a virtual
//! machine (measured: 2 ms on the reference machine, longer than a whole linearization of the
//! paper's tests), so the caller starts at once and a thread joins when it wakes; the caller
//! never waits for a thread that has not started, so a fork-join is never much slower than the
//! work done alone.
//!
//! Why the threads spin before they park: for that wake-up latency. After a job (or a wake-up
//! that found none) a thread watches the job counter for [`SPIN_BEFORE_PARKING`], calling
//! `sched_yield` every 64 looks, before it sleeps on the condition variable, as OpenMP
//! runtimes do (their "block time"). A solve linearizes every few milliseconds, so its threads
//! stay awake from one linearization to the next; they park when the solve ends. The price: on
//! a machine shared with other work, a solver with more than one thread keeps those cores busy
//! during its solve.
//!
//! Determinism: every step's derivatives are computed by the same code on the same inputs
//! whichever thread runs them, so the linearization is bitwise identical for any thread count.

use crate::dynamics::DiscreteDynamics;
use crate::error::{Error, Result};
use std::marker::PhantomData;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The most threads a solver may use.
pub const MAX_THREADS: usize = 64;

/// How long a thread watches for the next job after one before it parks (module doc).
pub const SPIN_BEFORE_PARKING: Duration = Duration::from_millis(20);

/// Locks `m`; a lock poisoned by a panic is still usable (the panic is re-raised by the fork-join).
pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// A job: a lifetime-erased pointer to the caller's closure, valid while [`ForkJoin::run`] runs.
#[derive(Clone, Copy)]
struct Job(*const (dyn Fn(usize) + Sync));

// SAFETY: the pointee is `Sync`, and `run` keeps it alive until no thread runs it any more.
unsafe impl Send for Job {}

struct State {
    /// The current job; `None` once the caller is done (a thread that wakes later skips it).
    job: Option<Job>,
    /// Jobs posted so far: a thread runs each at most once.
    epoch: u64,
    /// Threads running the current job.
    running: usize,
    /// Threads that have started their loop.
    started: usize,
    stop: bool,
}

struct Shared {
    state: Mutex<State>,
    /// `State::epoch`, readable without the lock by a spinning thread.
    posted: AtomicU64,
    work: Condvar,
    done: Condvar,
    panicked: AtomicBool,
}

/// `threads - 1` threads, watching or parked, that help the caller with a closure.
pub(crate) struct ForkJoin {
    shared: Arc<Shared>,
    handles: Vec<JoinHandle<()>>,
}

impl ForkJoin {
    /// Starts `threads - 1` threads (the caller is thread 0) and returns once each has entered
    /// its loop: whatever a thread's start costs (an allocation by the system, say) is spent
    /// here, not in a fork-join.
    pub(crate) fn new(threads: usize) -> Result<Self> {
        let shared = Arc::new(Shared {
            state: Mutex::new(State { job: None, epoch: 0, running: 0, started: 0, stop: false }),
            posted: AtomicU64::new(0),
            work: Condvar::new(),
            done: Condvar::new(),
            panicked: AtomicBool::new(false),
        });
        let mut pool = ForkJoin { shared, handles: Vec::with_capacity(threads - 1) };
        for id in 1..threads {
            let shared = Arc::clone(&pool.shared);
            let spawned =
                std::thread::Builder::new().name(format!("hddp-linearize-{id}")).spawn(move || work(&shared, id));
            match spawned {
                Ok(handle) => pool.handles.push(handle),
                // Dropping `pool` stops the threads already started.
                Err(e) => {
                    return Err(Error::invalid(
                        "threads",
                        format!("{threads}; could not start thread {id} ({e}); ask for fewer threads"),
                    ))
                }
            }
        }
        let mut state = lock(&pool.shared.state);
        while state.started < threads - 1 {
            state = pool.shared.done.wait(state).unwrap_or_else(PoisonError::into_inner);
        }
        drop(state);
        Ok(pool)
    }

    /// Runs `f(0)` here while the other threads run `f(1) .. f(threads - 1)` as they wake (a
    /// thread that wakes after `f(0)` returned skips the job, so `f` must share its work out
    /// dynamically); returns when no thread runs `f` any more. A panic in any of them is
    /// re-raised here.
    pub(crate) fn run(&self, f: &(dyn Fn(usize) + Sync)) {
        // SAFETY: only the lifetime is erased; a thread uses the pointer only while it counts
        // itself in `running`, and this function does not return before `running` is 0 with
        // the job withdrawn.
        let erased: *const (dyn Fn(usize) + Sync + 'static) = unsafe { std::mem::transmute(f) };
        {
            let mut state = lock(&self.shared.state);
            state.job = Some(Job(erased));
            state.epoch += 1;
            self.shared.posted.store(state.epoch, Ordering::Release);
        }
        self.shared.work.notify_all();
        let here = catch_unwind(AssertUnwindSafe(|| f(0)));
        let mut state = lock(&self.shared.state);
        state.job = None;
        while state.running > 0 {
            state = self.shared.done.wait(state).unwrap_or_else(PoisonError::into_inner);
        }
        drop(state);
        if let Err(payload) = here {
            resume_unwind(payload);
        }
        if self.shared.panicked.swap(false, Ordering::AcqRel) {
            panic!("a linearization thread panicked");
        }
    }
}

/// A helper thread's loop: watch, then wait, for a job it has not run; run it; report.
fn work(shared: &Shared, id: usize) {
    let mut seen = 0;
    let mut state = lock(&shared.state);
    state.started += 1;
    shared.done.notify_all();
    let runnable = |state: &State, seen: u64| state.stop || (state.job.is_some() && state.epoch != seen);
    loop {
        if !runnable(&state, seen) {
            // A job withdrawn before this thread saw it is skipped for good.
            seen = state.epoch;
            drop(state);
            spin_for_job(shared, seen);
            state = lock(&shared.state);
            if !runnable(&state, seen) {
                // Parks once; woken (for a job, maybe already withdrawn, or spuriously), it
                // goes back to watching from the top.
                state = shared.work.wait(state).unwrap_or_else(PoisonError::into_inner);
            }
            continue;
        }
        if state.stop {
            return;
        }
        seen = state.epoch;
        let job = state.job.expect("checked above");
        state.running += 1;
        drop(state);
        // SAFETY: counted in `running`, so `run` has not returned and the closure is alive.
        let f = unsafe { &*job.0 };
        if catch_unwind(AssertUnwindSafe(|| f(id))).is_err() {
            shared.panicked.store(true, Ordering::Release);
        }
        state = lock(&shared.state);
        state.running -= 1;
        if state.running == 0 {
            shared.done.notify_all();
        }
    }
}

/// Watches `shared.posted` for a job after `seen` for at most [`SPIN_BEFORE_PARKING`],
/// calling `sched_yield` every 64 looks.
fn spin_for_job(shared: &Shared, seen: u64) {
    let start = Instant::now();
    let mut looks = 0u32;
    while shared.posted.load(Ordering::Acquire) == seen {
        if spin(&mut looks) && start.elapsed() >= SPIN_BEFORE_PARKING {
            return;
        }
    }
}

/// One look of a spin-wait: `sched_yield` every 64th look (the awaited thread may be waiting
/// for a core), a spin-loop hint otherwise; `true` when it yielded.
fn spin(looks: &mut u32) -> bool {
    *looks = looks.wrapping_add(1);
    let yielded = looks.is_multiple_of(64);
    if yielded {
        std::thread::yield_now();
    } else {
        std::hint::spin_loop();
    }
    yielded
}

impl Drop for ForkJoin {
    fn drop(&mut self) {
        {
            let mut state = lock(&self.shared.state);
            state.stop = true;
            // Wakes a spinning thread too: it then finds `stop`.
            state.epoch += 1;
            self.shared.posted.store(state.epoch, Ordering::Release);
        }
        self.shared.work.notify_all();
        for handle in self.handles.drain(..) {
            let _ = handle.join();
        }
    }
}

/// What one thread of the linearization owns: its dynamics workspace, its next-state scratch
/// and the first error it met.
pub(crate) struct Slot<W> {
    pub ws: W,
    pub x_next: Vec<f64>,
    pub error: Option<(usize, Error)>,
}

/// The work of one step for [`Workers::for_each_step`]: `f(thread, its slot, step)`.
pub(crate) type StepFn<'a, W> = dyn Fn(usize, &mut Slot<W>, usize) -> Result<()> + Sync + 'a;

/// The threads of a linearization, their slots, and which steps of the current fork-join are
/// done; built once per solver.
pub(crate) struct Workers<D: DiscreteDynamics> {
    pool: Option<ForkJoin>,
    pub slots: Vec<Mutex<Slot<D::Workspace>>>,
    /// Per step of the horizon, whether its work is done (set after it succeeded).
    done: Vec<AtomicBool>,
    /// Whether a step of the current fork-join failed or panicked.
    failed: AtomicBool,
}

/// What the caller's first job of [`Workers::for_each_step_after`] sees of the steps: it may
/// wait for one, and run unclaimed ones itself meanwhile.
pub(crate) struct Steps<'a, W> {
    claims: &'a Claims<'a, W>,
    slot: &'a mut Slot<W>,
}

impl<W> Steps<'_, W> {
    /// Waits until step `i` is done, running unclaimed steps here meanwhile (the steps are
    /// claimed from the end of the horizon, so a backward sweep behind them waits little);
    /// `false` if a step failed (the fork-join then returns the earliest failed step's error),
    /// and whatever `i`'s outputs are then, they must not be read.
    pub(crate) fn wait_for(&mut self, i: usize) -> bool {
        assert!(i < self.claims.n, "step {i} of a fork-join over {}", self.claims.n);
        let mut looks = 0u32;
        loop {
            if self.claims.done[i].load(Ordering::Acquire) {
                return true;
            }
            if self.claims.failed.load(Ordering::Acquire) {
                return false;
            }
            if !self.claims.run_one(0, self.slot) {
                spin(&mut looks); // step i is another thread's
            }
        }
    }
}

/// The steps of one fork-join: claimed one at a time, from the last.
struct Claims<'a, W> {
    next: AtomicUsize,
    n: usize,
    f: &'a StepFn<'a, W>,
    done: &'a [AtomicBool],
    failed: &'a AtomicBool,
}

impl<W> Claims<'_, W> {
    /// Claims the next step and runs it on thread `t`; `false` if none was left. A failed
    /// step's error is kept in `slot` if it is the earliest the slot has seen; a step that
    /// fails or panics marks the fork-join failed, so that nobody waits for it.
    fn run_one(&self, t: usize, slot: &mut Slot<W>) -> bool {
        // Looked at first, so that a waiting caller does not keep incrementing the counter.
        if self.next.load(Ordering::Relaxed) >= self.n {
            return false;
        }
        let claim = self.next.fetch_add(1, Ordering::Relaxed);
        if claim >= self.n {
            return false;
        }
        let i = self.n - 1 - claim;
        let unwinding = FailOnUnwind(self.failed);
        match (self.f)(t, slot, i) {
            Ok(()) => self.done[i].store(true, Ordering::Release),
            Err(e) => {
                if slot.error.as_ref().is_none_or(|(j, _)| i < *j) {
                    slot.error = Some((i, e));
                }
                self.failed.store(true, Ordering::Release);
            }
        }
        std::mem::forget(unwinding);
        true
    }
}

/// Marks the fork-join failed when dropped, which only happens if its step panicked.
struct FailOnUnwind<'a>(&'a AtomicBool);

impl Drop for FailOnUnwind<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

impl<D: DiscreteDynamics> Workers<D> {
    /// `threads` workers for `dynamics` (1: no extra thread), for fork-joins over at most
    /// `steps` steps.
    pub(crate) fn new(dynamics: &D, threads: usize, steps: usize) -> Result<Self> {
        let slots = (0..threads)
            .map(|_| Ok(Mutex::new(Slot { ws: dynamics.workspace()?, x_next: vec![0.0; dynamics.nx()], error: None })))
            .collect::<Result<Vec<_>>>()?;
        let pool = if threads > 1 { Some(ForkJoin::new(threads)?) } else { None };
        let done = (0..steps).map(|_| AtomicBool::new(false)).collect();
        Ok(Workers { pool, slots, done, failed: AtomicBool::new(false) })
    }

    /// The caller's workspace (slot 0), for what runs on the caller's thread alone: rollouts.
    pub(crate) fn caller_ws(&mut self) -> &mut D::Workspace {
        &mut self.slots[0].get_mut().unwrap_or_else(PoisonError::into_inner).ws
    }

    /// Runs `f(0)` here and `f(t)` on the threads that wake in time ([`ForkJoin::run`]).
    pub(crate) fn run(&self, f: &(dyn Fn(usize) + Sync)) {
        match &self.pool {
            Some(pool) => pool.run(f),
            None => f(0),
        }
    }

    /// Runs `f(t, slot, i)` for every step `i < n`, each claimed exactly once from a counter
    /// (from the last step down) by one of the threads (`t`, with its slot); the error of the
    /// earliest step that failed, whatever the threads (a thread goes on after a failed step,
    /// so every step is run by someone).
    pub(crate) fn for_each_step(&self, n: usize, f: &StepFn<'_, D::Workspace>) -> Result<()> {
        self.for_each_step_after(&mut |_| Ok(()), n, f)
    }

    /// [`Self::for_each_step`], the caller running `first` before it claims steps, while the
    /// other threads start on them: work that is not shared out step by step (the tasks'
    /// derivatives, which use the tasks' own workspaces; a sweep backwards over the steps'
    /// outputs, which waits for each with [`Steps::wait_for`]) overlaps theirs. The error of
    /// the earliest failed step if any, else `first`'s. One fork-join at a time: the steps'
    /// flags are the workers' (the solver that owns them calls it from one thread).
    pub(crate) fn for_each_step_after(
        &self,
        first: &mut (dyn FnMut(&mut Steps<'_, D::Workspace>) -> Result<()> + Send),
        n: usize,
        f: &StepFn<'_, D::Workspace>,
    ) -> Result<()> {
        assert!(n <= self.done.len(), "{n} steps for workers built for {}", self.done.len());
        for slot in &self.slots {
            lock(slot).error = None;
        }
        for d in &self.done[..n] {
            d.store(false, Ordering::Relaxed);
        }
        self.failed.store(false, Ordering::Relaxed);
        let claims = Claims { next: AtomicUsize::new(0), n, f, done: &self.done, failed: &self.failed };
        let first = Mutex::new((first, Ok(())));
        self.run(&|t| {
            let mut slot = lock(&self.slots[t]);
            if t == 0 {
                let mut guard = lock(&first);
                let (run, result) = &mut *guard;
                *result = run(&mut Steps { claims: &claims, slot: &mut slot });
            }
            while claims.run_one(t, &mut slot) {}
        });
        let mut earliest: Option<(usize, Error)> = None;
        for slot in &self.slots {
            if let Some((i, e)) = lock(slot).error.take() {
                if earliest.as_ref().is_none_or(|(j, _)| i < *j) {
                    earliest = Some((i, e));
                }
            }
        }
        match earliest {
            Some((_, e)) => Err(e),
            None => first.into_inner().unwrap_or_else(PoisonError::into_inner).1,
        }
    }
}

/// Per-step outputs shared by the threads of [`Workers::for_each_step`], each element written
/// by the one thread that claimed its step.
pub(crate) struct Disjoint<'a, T> {
    ptr: *mut T,
    len: usize,
    _items: PhantomData<&'a mut [T]>,
}

// SAFETY: the threads reach disjoint elements only (`Disjoint::get`'s contract).
unsafe impl<T: Send> Sync for Disjoint<'_, T> {}

impl<'a, T> Disjoint<'a, T> {
    /// Shares `items`, borrowed mutably for as long as the result lives.
    pub(crate) fn new(items: &'a mut [T]) -> Self {
        Disjoint { ptr: items.as_mut_ptr(), len: items.len(), _items: PhantomData }
    }

    /// Element `i` (panics if out of range).
    ///
    /// # Safety
    /// No other reference to element `i` may be alive: call it only for the step `i` that
    /// [`Workers::for_each_step`] handed to this call of its closure.
    #[allow(clippy::mut_from_ref)]
    pub(crate) unsafe fn get(&self, i: usize) -> &mut T {
        assert!(i < self.len, "step {i} of {}", self.len);
        // SAFETY: in range (above), and unaliased by the caller's contract.
        unsafe { &mut *self.ptr.add(i) }
    }

    /// Element `i`, to read, for as long as the items stay borrowed (panics if out of range).
    ///
    /// # Safety
    /// Nobody may write element `i` any more: call it only once its step is done
    /// ([`Steps::wait_for`] returned `true`).
    pub(crate) unsafe fn done(&self, i: usize) -> &'a T
    where
        T: Sync,
    {
        assert!(i < self.len, "step {i} of {}", self.len);
        // SAFETY: in range (above), and no longer written by the caller's contract.
        unsafe { &*self.ptr.add(i) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    #[test]
    fn a_fork_join_shares_out_every_item_once_and_runs_each_thread_at_most_once() {
        let pool = ForkJoin::new(3).unwrap();
        for _ in 0..50 {
            let next = AtomicUsize::new(0);
            let done: Vec<AtomicUsize> = (0..100).map(|_| AtomicUsize::new(0)).collect();
            let runs: Vec<AtomicUsize> = (0..3).map(|_| AtomicUsize::new(0)).collect();
            pool.run(&|t| {
                runs[t].fetch_add(1, Ordering::Relaxed);
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= done.len() {
                        break;
                    }
                    done[i].fetch_add(1, Ordering::Relaxed);
                }
            });
            assert!(done.iter().all(|d| d.load(Ordering::Relaxed) == 1));
            assert_eq!(runs[0].load(Ordering::Relaxed), 1, "the caller runs its part");
            assert!(runs.iter().all(|r| r.load(Ordering::Relaxed) <= 1));
        }
    }

    #[test]
    fn the_callers_first_job_runs_once_and_its_error_comes_after_the_steps() {
        use crate::dynamics::LinearSystem;
        use nalgebra::{DMatrix, DVector};
        let sys = LinearSystem::new(DMatrix::identity(2, 2), DMatrix::identity(2, 1), DVector::zeros(2)).unwrap();
        for threads in [1, 3] {
            let workers = Workers::new(&sys, threads, 40).unwrap();
            let done: Vec<AtomicUsize> = (0..40).map(|_| AtomicUsize::new(0)).collect();
            let (mut runs, mut on) = (0, None);
            let step = |_: usize, _: &mut Slot<_>, i: usize| -> Result<()> {
                done[i].fetch_add(1, Ordering::Relaxed);
                Ok(())
            };
            let mut first = |_: &mut Steps<'_, _>| -> Result<()> {
                runs += 1;
                on = Some(std::thread::current().id());
                Err(Error::invalid("first", "fails"))
            };
            let result = workers.for_each_step_after(&mut first, done.len(), &step);
            assert!(matches!(result, Err(Error::Invalid { .. })), "{threads} threads: {result:?}");
            assert_eq!((runs, on), (1, Some(std::thread::current().id())), "{threads} threads");
            assert!(done.iter().all(|d| d.load(Ordering::Relaxed) == 1), "{threads} threads: every step once");
            // A failed step's error comes first.
            let failing = |_: usize, _: &mut Slot<_>, i: usize| -> Result<()> {
                if i == 7 {
                    Err(Error::Numerical { what: "step".into(), message: "7".into() })
                } else {
                    Ok(())
                }
            };
            let result = workers.for_each_step_after(&mut |_| Err(Error::invalid("first", "fails")), 40, &failing);
            assert!(matches!(result, Err(Error::Numerical { .. })), "{threads} threads: {result:?}");
        }
    }

    #[test]
    fn a_sweep_in_the_first_job_sees_every_step_done_and_a_failed_step_ends_its_wait() {
        use crate::dynamics::LinearSystem;
        use nalgebra::{DMatrix, DVector};
        let sys = LinearSystem::new(DMatrix::identity(2, 2), DMatrix::identity(2, 1), DVector::zeros(2)).unwrap();
        for threads in [1, 2, 3] {
            let workers = Workers::new(&sys, threads, 60).unwrap();
            for _ in 0..20 {
                let written: Vec<AtomicUsize> = (0..60).map(|_| AtomicUsize::new(0)).collect();
                let step = |_: usize, _: &mut Slot<_>, i: usize| -> Result<()> {
                    written[i].store(i + 1, Ordering::Relaxed);
                    Ok(())
                };
                let mut seen = Vec::with_capacity(60);
                let mut sweep = |steps: &mut Steps<'_, _>| -> Result<()> {
                    for i in (0..60).rev() {
                        assert!(steps.wait_for(i), "{threads} threads: step {i} never done");
                        seen.push(written[i].load(Ordering::Relaxed));
                    }
                    Ok(())
                };
                workers.for_each_step_after(&mut sweep, 60, &step).unwrap();
                assert_eq!(
                    seen,
                    (1..=60).rev().collect::<Vec<_>>(),
                    "{threads} threads: a step's output before it was done"
                );
            }
            // A failed step: the wait for it (or a later one) returns false instead of hanging,
            // and the step's error is the fork-join's.
            let failing = |_: usize, _: &mut Slot<_>, i: usize| -> Result<()> {
                if i == 30 {
                    Err(Error::Numerical { what: "step".into(), message: "30".into() })
                } else {
                    Ok(())
                }
            };
            let mut waited = None;
            let mut sweep = |steps: &mut Steps<'_, _>| -> Result<()> {
                waited = (0..60).rev().find(|&i| !steps.wait_for(i));
                Ok(())
            };
            let result = workers.for_each_step_after(&mut sweep, 60, &failing);
            assert!(matches!(&result, Err(Error::Numerical { message, .. }) if message == "30"), "{result:?}");
            assert!(
                waited.is_some_and(|i| i <= 30),
                "{threads} threads: the sweep went past the failed step: {waited:?}"
            );
        }
    }

    #[test]
    fn a_panicking_step_does_not_leave_the_first_job_waiting() {
        use crate::dynamics::LinearSystem;
        use nalgebra::{DMatrix, DVector};
        let sys = LinearSystem::new(DMatrix::identity(2, 2), DMatrix::identity(2, 1), DVector::zeros(2)).unwrap();
        for threads in [1, 2] {
            let workers = Workers::new(&sys, threads, 10).unwrap();
            let panicking = |_: usize, _: &mut Slot<_>, i: usize| -> Result<()> {
                assert!(i != 5, "step 5 fails");
                Ok(())
            };
            let caught = catch_unwind(AssertUnwindSafe(|| {
                workers.for_each_step_after(
                    &mut |steps| {
                        (0..10).rev().all(|i| steps.wait_for(i));
                        Ok(())
                    },
                    10,
                    &panicking,
                )
            }));
            assert!(caught.is_err(), "{threads} threads: the panic was lost");
        }
    }

    #[test]
    fn a_panic_on_a_thread_reaches_the_caller_and_the_pool_still_works() {
        let pool = ForkJoin::new(2).unwrap();
        // The caller waits for thread 1 to start, so that it surely runs (and fails).
        let started = AtomicBool::new(false);
        let caught = catch_unwind(AssertUnwindSafe(|| {
            pool.run(&|t| {
                if t == 1 {
                    started.store(true, Ordering::Release);
                    panic!("thread 1 fails");
                }
                while !started.load(Ordering::Acquire) {
                    std::thread::yield_now();
                }
            })
        }));
        assert!(caught.is_err(), "the panic of thread 1 was lost");
        let count = AtomicUsize::new(0);
        pool.run(&|_| {
            count.fetch_add(1, Ordering::Relaxed);
        });
        assert!((1..=2).contains(&count.load(Ordering::Relaxed)), "the pool runs again");
    }
}
