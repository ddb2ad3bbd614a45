//! Solvers of prioritized optimal control: HDDP and its two baselines.
mod backward;
mod linalg;
mod linearize;
mod settings;
mod trajectory;

pub use settings::{Settings, SettingsBuilder};
pub use trajectory::Trajectory;
