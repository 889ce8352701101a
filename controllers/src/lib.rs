//! Pure, deterministic, allocation-free controllers and robot models.
//!
//! A controller is `new(params)` then `step(&mut self, &Input) -> Output`; `Input` carries `dt`
//! and every measurement, so logging the inputs is enough to replay a run bit for bit.
//! No clocks, no I/O, nalgebra fixed-size types only.

pub mod aism;
pub mod dnn;
pub mod handover;
pub mod dc_motor;
pub mod model;
pub mod one_side_smc;
pub mod pinv;
pub mod task_priority;
pub mod transport;
