//! The `hddp` command line.

fn main() {}
