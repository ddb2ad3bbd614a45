//! Generated code under concurrency: evaluating the generated dynamics, derivatives, gravity
//! and frame kinematics from several threads at once gives bit-for-bit the results of one
//! thread. Work arrays belong to each caller's workspace, so nothing is shared between calls
//! (a generated file with static work memory, or a workspace shared behind the wrappers' back,
//! would make the threads overwrite each other's intermediates and fail this test).

use hddp::dynamics::{DiscreteDynamics, FrameKinematics, SemiImplicitEuler};
use hddp::robots::{self, check, Robot};
use nalgebra::{DMatrix, Matrix3xX};
use rand::rngs::StdRng;
use rand::SeedableRng;

/// Every output of every generated function of `robot` at one state, concatenated.
fn evaluate(robot: Robot, ws: &mut Workspaces, x: &[f64], u: &[f64]) -> Vec<f64> {
    let (n, nx) = (robot.nv(), robot.nx());
    let dynamics = robot.dynamics();
    let mut out = Vec::new();
    let mut x_next = vec![0.0; nx];
    dynamics.step(&mut ws.dynamics, x, u, &mut x_next).unwrap();
    out.extend_from_slice(&x_next);
    let (mut fx, mut fu) = (DMatrix::zeros(nx, nx), DMatrix::zeros(nx, n));
    dynamics.derivatives(&mut ws.dynamics, x, u, &mut x_next, &mut fx, &mut fu).unwrap();
    out.extend_from_slice(&x_next);
    out.extend_from_slice(fx.as_slice());
    out.extend_from_slice(fu.as_slice());
    let mut g = vec![0.0; n];
    robot.gravity(&mut ws.gravity, &x[..n], &mut g).unwrap();
    out.extend_from_slice(&g);
    let mut jacobian = Matrix3xX::zeros(n);
    for frame in &mut ws.frames {
        out.extend_from_slice(frame.position(&x[..n]).unwrap().as_slice());
        out.extend_from_slice(frame.position_jacobian(&x[..n], &mut jacobian).unwrap().as_slice());
        out.extend_from_slice(jacobian.as_slice());
    }
    out
}

struct Workspaces {
    dynamics: <robots::RobotDynamics as DiscreteDynamics>::Workspace,
    gravity: robots::Workspace,
    frames: Vec<robots::RobotFrame>,
}

impl Workspaces {
    fn new(robot: Robot) -> Self {
        Workspaces {
            dynamics: robot.dynamics().workspace().unwrap(),
            gravity: robot.gravity_workspace().unwrap(),
            frames: robot.frame_names().map(|f| robot.frame(f).unwrap()).collect(),
        }
    }
}

fn states(robot: Robot, count: usize, seed: u64) -> Vec<(Vec<f64>, Vec<f64>)> {
    let model = robot.native_model().unwrap();
    let mut rng = StdRng::seed_from_u64(seed);
    (0..count).map(|_| check::random_state(&model, &mut rng).unwrap()).collect()
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

const THREADS: usize = 4;

#[test]
fn generated_functions_give_the_same_bits_from_several_threads() {
    for robot in robots::all() {
        let samples = states(robot, 500, 11);
        let start = std::sync::Barrier::new(THREADS);
        let mut ws = Workspaces::new(robot);
        let reference: Vec<Vec<u64>> = samples.iter().map(|(x, u)| bits(&evaluate(robot, &mut ws, x, u))).collect();
        // Each thread walks all states from a different offset, so that at any moment the
        // threads evaluate different states with the same functions.
        let results: Vec<Vec<(usize, Vec<u64>)>> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..THREADS)
                .map(|t| {
                    let (samples, start) = (&samples, &start);
                    scope.spawn(move || {
                        let mut ws = Workspaces::new(robot);
                        start.wait();
                        let m = samples.len();
                        (0..m)
                            .map(|k| {
                                let i = (k + t * m / THREADS) % m;
                                let (x, u) = &samples[i];
                                (i, bits(&evaluate(robot, &mut ws, x, u)))
                            })
                            .collect()
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().expect("no thread panics")).collect()
        });
        for (t, list) in results.iter().enumerate() {
            assert_eq!(list.len(), samples.len());
            for (i, got) in list {
                assert!(got == &reference[*i], "{}: thread {t} differs from one thread at state {i}", robot.name());
            }
        }
    }
}

#[test]
fn the_native_dynamics_give_the_same_bits_from_several_threads() {
    let robot = robots::robot("coman").unwrap();
    let native = SemiImplicitEuler::new(robot.native_model().unwrap(), robot.dt()).unwrap();
    let samples = states(robot, 40, 5);
    let (nx, nu) = (native.nx(), native.nu());
    let run = |ws: &mut _, x: &[f64], u: &[f64]| {
        let (mut x_next, mut fx, mut fu) = (vec![0.0; nx], DMatrix::zeros(nx, nx), DMatrix::zeros(nx, nu));
        native.derivatives(ws, x, u, &mut x_next, &mut fx, &mut fu).unwrap();
        let mut all = x_next;
        all.extend_from_slice(fx.as_slice());
        all.extend_from_slice(fu.as_slice());
        bits(&all)
    };
    let mut ws = native.workspace().unwrap();
    let reference: Vec<Vec<u64>> = samples.iter().map(|(x, u)| run(&mut ws, x, u)).collect();
    std::thread::scope(|scope| {
        for t in 0..THREADS {
            let (samples, reference, run, native) = (&samples, &reference, &run, &native);
            scope.spawn(move || {
                let mut ws = native.workspace().unwrap();
                for k in 0..samples.len() {
                    let i = (k + t * 7) % samples.len();
                    assert!(run(&mut ws, &samples[i].0, &samples[i].1) == reference[i], "thread {t}, state {i}");
                }
            });
        }
    });
}
