//! The AVX2 build of the generated C (`build.rs`) gives the portable build's results bit for
//! bit, for every function of every generated robot, so that a solve's iterates do not depend
//! on the CPU it runs on.

use hddp::robots;

/// Deterministic inputs in [-1.5, 1.5) (a 64-bit LCG), distinct per robot, function and sample.
fn inputs(seed: u64, lengths: &[usize]) -> Vec<Vec<f64>> {
    let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    lengths
        .iter()
        .map(|&n| {
            (0..n)
                .map(|_| {
                    state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    3.0 * ((state >> 11) as f64 / (1u64 << 53) as f64) - 1.5
                })
                .collect()
        })
        .collect()
}

#[test]
fn the_avx2_build_of_the_generated_code_gives_the_portable_results_bit_for_bit() {
    let mut checked = 0;
    for robot in robots::all() {
        for (f, function) in robot.functions().into_iter().enumerate() {
            if !function.runs_avx2() {
                continue;
            }
            let mut fast = function.workspace().unwrap();
            let mut portable = function.portable_workspace().unwrap();
            let in_lengths: Vec<usize> = function.inputs.iter().map(|s| s.rows * s.cols).collect();
            let out_lengths: Vec<usize> = function.outputs.iter().map(|s| s.rows * s.cols).collect();
            for sample in 0..8u64 {
                let x = inputs((checked as u64) << 8 | (f as u64) << 4 | sample, &in_lengths);
                let x: Vec<&[f64]> = x.iter().map(Vec::as_slice).collect();
                let mut a: Vec<Vec<f64>> = out_lengths.iter().map(|&n| vec![f64::NAN; n]).collect();
                let mut b = a.clone();
                {
                    let mut outs: Vec<&mut [f64]> = a.iter_mut().map(Vec::as_mut_slice).collect();
                    function.call(&mut fast, &x, &mut outs).unwrap();
                }
                {
                    let mut outs: Vec<&mut [f64]> = b.iter_mut().map(Vec::as_mut_slice).collect();
                    function.call(&mut portable, &x, &mut outs).unwrap();
                }
                for (k, (ya, yb)) in a.iter().zip(&b).enumerate() {
                    for (i, (p, q)) in ya.iter().zip(yb).enumerate() {
                        assert!(p.is_finite(), "{}: output {k}[{i}] is {p}", function.symbol);
                        assert_eq!(
                            p.to_bits(),
                            q.to_bits(),
                            "{} on {}: output '{}'[{i}] is {p:e} in the AVX2 build, {q:e} in the portable one",
                            function.symbol,
                            robot.name(),
                            function.outputs[k].name
                        );
                    }
                }
            }
            checked += 1;
        }
    }
    if checked == 0 {
        println!("no AVX2 build on this CPU or target: nothing to compare");
    }
}
