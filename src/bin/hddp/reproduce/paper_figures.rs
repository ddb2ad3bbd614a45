//! The paper's published figures (Romano et al., ICRA 2015, Tables I and II), printed beside
//! ours. Errors in m^2, times in s (Matlab 2012b on a 3.2 GHz Xeon).

/// Table I: (test, method, [task errors], iterations, CPU time s).
pub const TABLE1: &[(u8, &str, &[f64], f64, f64)] = &[
    (1, "POC", &[4.07e-7, 1.59e-2], 13.0, 139.0),
    (1, "HDDP", &[1.87e-8, 1.22e-2], 411.0, 107.0),
    (2, "POC", &[5.03e-7, 1.39e-2, 2.87e-2], 28.0, 511.0),
    (2, "HDDP", &[1.42e-8, 1.24e-2, 2.24e-2], 382.0, 136.0),
    (3, "POC", &[6.73e-7, 1.44e-5], 21.0, 206.0),
    (3, "HDDP", &[4.75e-9, 3.98e-9], 281.0, 187.0),
];

/// Table II: (w, weighted HDDP [3 task errors], iLQR [3 task errors]).
pub const TABLE2: &[(f64, [f64; 3], [f64; 3])] = &[
    (1e1, [7.27e-4, 2.03e-2, 7.51e-2], [7.2e-4, 2.0e-2, 7.5e-2]),
    (1e2, [1.38e-6, 1.43e-2, 2.86e-2], [1.3e-6, 1.43e-2, 2.78e-2]),
    (1e3, [1.14e-8, 1.44e-2, 2.37e-2], [9.5e-9, 1.44e-2, 2.36e-2]),
    (1e4, [6.64e-10, 1.44e-2, 2.37e-2], [7.56e-6, 1.47e-2, 2.32e-2]),
    (1e5, [6.64e-10, 1.44e-2, 2.37e-2], [3.49e-6, 1.46e-2, 2.3e-2]),
    (1e6, [4.1e-4, 1.44e-2, 2.41e-2], [2.37e-3, 1.33e-2, 3.33e-2]),
];

/// The paper's figures of one test and method of Table I.
pub fn table1(test: u8, method: &str) -> Option<(&'static [f64], f64, f64)> {
    TABLE1.iter().find(|r| r.0 == test && r.1 == method).map(|r| (r.2, r.3, r.4))
}
