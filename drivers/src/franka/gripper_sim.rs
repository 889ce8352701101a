//! Kinematic Franka Hand model used by the gripper server: finger motion at the commanded
//! speed, homing, grasp with the libfranka epsilon rule, Stop, and an object that can be placed
//! between the fingers or taken away (a handover). Pure and clock-free: stepped by `dt`.

use serde::{Deserialize, Serialize};

/// Result of a finished gripper action, as the status the server replies with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ActionOutcome {
    /// kSuccess (0).
    Success,
    /// kFail (1): rejected (bad argument) or failed.
    Fail,
    /// kUnsuccessful (2): ran, but e.g. the grasp did not hold / the move was blocked.
    Unsuccessful,
    /// kAborted (3): cut short by Stop or by a newer action.
    Aborted,
}

/// A motion the hand can run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Action {
    /// Close, then open fully; sets `max_width`.
    Homing,
    /// Move to `width` (m) at `speed` (m/s, rate of the total opening).
    Move {
        /// Target opening, m.
        width: f64,
        /// Speed, m/s.
        speed: f64,
    },
    /// Close at `speed` until stalled (object or fully closed), then apply `force`; success
    /// iff `width − epsilon_inner < d < width + epsilon_outer` for the final opening d.
    Grasp {
        /// Commanded width, m.
        width: f64,
        /// Tolerance below `width`, m.
        epsilon_inner: f64,
        /// Tolerance above `width`, m.
        epsilon_outer: f64,
        /// Speed, m/s.
        speed: f64,
        /// Force, N.
        force: f64,
    },
}

/// Parameters of the emulated hand.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandConfig {
    /// Opening after homing, m (real hands report about 0.081).
    pub max_width: f64,
    /// Start un-homed with `max_width = 0` (reproduces franka_ros #276) instead of homed.
    pub start_unhomed: bool,
    /// Homing speed, m/s.
    pub homing_speed: f64,
    /// Largest accepted speed, m/s.
    pub max_speed: f64,
    /// Largest accepted force, N.
    pub max_force: f64,
    /// Width of an object between the fingers, m (`None`: empty hand).
    pub object_width: Option<f64>,
    /// Reported temperature, °C.
    pub temperature: u16,
}

impl Default for HandConfig {
    fn default() -> Self {
        Self {
            max_width: 0.0805,
            start_unhomed: false,
            homing_speed: 0.05,
            max_speed: 0.2,
            max_force: 140.0,
            object_width: None,
            temperature: 31,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Homing {
        closing: bool,
    },
    Move {
        target: f64,
        speed: f64,
    },
    Grasp {
        target: f64,
        eps_in: f64,
        eps_out: f64,
        speed: f64,
    },
}

/// The hand's state and the running action (at most one; its id is the caller's).
#[derive(Debug, Clone)]
pub struct HandSim {
    config: HandConfig,
    width: f64,
    max_width: f64,
    is_grasped: bool,
    object: Option<f64>,
    running: Option<(u32, Phase)>,
}

/// A snapshot of what the hand reports in GripperState.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HandState {
    /// Opening, m.
    pub width: f64,
    /// Maximum opening from homing, m.
    pub max_width: f64,
    /// An object is held.
    pub is_grasped: bool,
    /// °C.
    pub temperature: u16,
}

fn finite_pos(v: f64) -> bool {
    v.is_finite() && v > 0.0
}

impl HandSim {
    /// A hand open at `max_width` (or closed and un-homed).
    pub fn new(config: HandConfig) -> Self {
        let max_width = if config.start_unhomed {
            0.0
        } else {
            config.max_width
        };
        Self {
            width: max_width,
            max_width,
            is_grasped: false,
            object: config.object_width,
            running: None,
            config,
        }
    }

    /// Current reported state.
    pub fn state(&self) -> HandState {
        HandState {
            width: self.width,
            max_width: self.max_width,
            is_grasped: self.is_grasped,
            temperature: self.config.temperature,
        }
    }

    /// True while an action runs.
    pub fn busy(&self) -> bool {
        self.running.is_some()
    }

    /// Places an object of `width` between the fingers, or removes it (`None`). Removing a held
    /// object clears `is_grasped` (the object left the fingers).
    pub fn set_object(&mut self, width: Option<f64>) {
        self.object = width;
        if width.is_none() {
            self.is_grasped = false;
        }
    }

    /// Starts `action` for request `id`. Returns the outcomes of requests that finish at once:
    /// the rejected request itself (Fail), or an older action it aborted.
    pub fn start(&mut self, id: u32, action: Action) -> Vec<(u32, ActionOutcome)> {
        let mut done = Vec::new();
        let phase = match action {
            Action::Homing => Some(Phase::Homing { closing: true }),
            Action::Move { width, speed } => {
                if !width.is_finite()
                    || width < 0.0
                    || width > self.max_width + 1e-9
                    || !finite_pos(speed)
                    || speed > self.config.max_speed
                {
                    None
                } else {
                    Some(Phase::Move {
                        target: width,
                        speed,
                    })
                }
            }
            Action::Grasp {
                width,
                epsilon_inner,
                epsilon_outer,
                speed,
                force,
            } => {
                let ok = width.is_finite()
                    && width >= 0.0
                    && epsilon_inner.is_finite()
                    && epsilon_inner >= 0.0
                    && epsilon_outer.is_finite()
                    && epsilon_outer >= 0.0
                    && finite_pos(speed)
                    && speed <= self.config.max_speed
                    && finite_pos(force)
                    && force <= self.config.max_force
                    && self.max_width > 0.0;
                ok.then_some(Phase::Grasp {
                    target: width,
                    eps_in: epsilon_inner,
                    eps_out: epsilon_outer,
                    speed,
                })
            }
        };
        match phase {
            None => done.push((id, ActionOutcome::Fail)),
            Some(p) => {
                if let Some((old, _)) = self.running.take() {
                    done.push((old, ActionOutcome::Aborted));
                }
                // A new motion releases any grip first.
                self.is_grasped = false;
                self.running = Some((id, p));
            }
        }
        done
    }

    /// Stop: aborts the running action (if any) and releases the grip. Returns the aborted id.
    pub fn stop(&mut self) -> Option<(u32, ActionOutcome)> {
        self.is_grasped = false;
        self.running
            .take()
            .map(|(id, _)| (id, ActionOutcome::Aborted))
    }

    /// Lowest width the fingers can reach when closing from the current width.
    fn closing_floor(&self) -> f64 {
        match self.object {
            Some(o) if o <= self.width + 1e-12 => o,
            _ => 0.0,
        }
    }

    /// Advances by `dt` s; returns the action that finished in this step, if any.
    pub fn step(&mut self, dt: f64) -> Option<(u32, ActionOutcome)> {
        // A held object that is no longer in the band: not grasped anymore.
        if self.is_grasped && self.object.is_none() {
            self.is_grasped = false;
        }
        let (id, phase) = self.running?;
        match phase {
            Phase::Homing { closing } => {
                let v = self.config.homing_speed * dt;
                if closing {
                    let floor = self.closing_floor();
                    self.width = (self.width - v).max(floor);
                    if self.width <= floor + 1e-12 {
                        self.running = Some((id, Phase::Homing { closing: false }));
                    }
                } else {
                    self.width = (self.width + v).min(self.config.max_width);
                    if self.width >= self.config.max_width - 1e-12 {
                        self.max_width = self.config.max_width;
                        self.running = None;
                        return Some((id, ActionOutcome::Success));
                    }
                }
                None
            }
            Phase::Move { target, speed } => {
                let v = speed * dt;
                if target < self.width {
                    let floor = self.closing_floor().max(target);
                    self.width = (self.width - v).max(floor);
                    if self.width <= floor + 1e-12 {
                        self.running = None;
                        let blocked = floor > target + 1e-9;
                        return Some((
                            id,
                            if blocked {
                                ActionOutcome::Unsuccessful
                            } else {
                                ActionOutcome::Success
                            },
                        ));
                    }
                    None
                } else {
                    self.width = (self.width + v).min(target);
                    if self.width >= target - 1e-12 {
                        self.running = None;
                        return Some((id, ActionOutcome::Success));
                    }
                    None
                }
            }
            Phase::Grasp {
                target,
                eps_in,
                eps_out,
                speed,
            } => {
                // A grasp always closes until stalled: by the object, or at 0 if empty.
                let _ = target;
                let floor = self.closing_floor();
                self.width = (self.width - speed * dt).max(floor);
                let stalled = self.width <= floor + 1e-12;
                if !stalled {
                    return None;
                }
                self.running = None;
                let d = self.width;
                let held = self.object.is_some_and(|o| (o - d).abs() < 1e-9);
                let in_band = target - eps_in < d && d < target + eps_out;
                self.is_grasped = in_band && held;
                Some((
                    id,
                    if in_band {
                        ActionOutcome::Success
                    } else {
                        ActionOutcome::Unsuccessful
                    },
                ))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(h: &mut HandSim, max_ms: usize) -> Option<(u32, ActionOutcome, usize)> {
        for ms in 1..=max_ms {
            if let Some((id, o)) = h.step(1e-3) {
                return Some((id, o, ms));
            }
        }
        None
    }

    #[test]
    fn move_takes_distance_over_speed() {
        let mut h = HandSim::new(HandConfig::default());
        assert!(
            h.start(
                1,
                Action::Move {
                    width: 0.0405,
                    speed: 0.1
                }
            )
            .is_empty()
        );
        let (id, o, ms) = run(&mut h, 2000).expect("finishes");
        assert_eq!((id, o), (1, ActionOutcome::Success));
        assert!((399..=401).contains(&ms), "{ms}");
        assert!((h.state().width - 0.0405).abs() < 1e-9);
    }

    #[test]
    fn grasp_band_rule_and_object_removal() {
        let mut h = HandSim::new(HandConfig {
            object_width: Some(0.03),
            ..HandConfig::default()
        });
        let g = |w: f64| Action::Grasp {
            width: w,
            epsilon_inner: 0.005,
            epsilon_outer: 0.005,
            speed: 0.1,
            force: 40.0,
        };
        h.start(1, g(0.03));
        assert_eq!(run(&mut h, 2000).map(|r| r.1), Some(ActionOutcome::Success));
        assert!(h.state().is_grasped);
        h.set_object(None);
        h.step(1e-3);
        assert!(!h.state().is_grasped);
        // Object back, commanded 0.05: stalls at 0.03 < 0.05 - 0.005: unsuccessful.
        h.start(
            2,
            Action::Move {
                width: 0.08,
                speed: 0.1,
            },
        );
        run(&mut h, 2000);
        h.set_object(Some(0.03));
        h.start(3, g(0.05));
        assert_eq!(
            run(&mut h, 2000).map(|r| r.1),
            Some(ActionOutcome::Unsuccessful)
        );
        assert!(!h.state().is_grasped);
        // Empty hand, grasp(0) closes fully and "succeeds" by the band rule but holds nothing.
        h.set_object(None);
        h.start(4, g(0.0));
        assert_eq!(run(&mut h, 2000).map(|r| r.1), Some(ActionOutcome::Success));
        assert!(!h.state().is_grasped);
    }

    #[test]
    fn stop_aborts_and_bad_arguments_fail() {
        let mut h = HandSim::new(HandConfig::default());
        h.start(
            7,
            Action::Move {
                width: 0.0,
                speed: 0.01,
            },
        );
        h.step(1e-3);
        assert_eq!(h.stop(), Some((7, ActionOutcome::Aborted)));
        assert!(!h.busy());
        assert_eq!(
            h.start(
                8,
                Action::Move {
                    width: 0.5,
                    speed: 0.1
                }
            ),
            vec![(8, ActionOutcome::Fail)]
        );
        assert_eq!(
            h.start(
                9,
                Action::Move {
                    width: 0.01,
                    speed: f64::NAN
                }
            ),
            vec![(9, ActionOutcome::Fail)]
        );
    }

    #[test]
    fn homing_sets_max_width() {
        let mut h = HandSim::new(HandConfig {
            start_unhomed: true,
            homing_speed: 0.2,
            ..HandConfig::default()
        });
        assert_eq!(h.state().max_width, 0.0);
        h.start(1, Action::Homing);
        assert_eq!(run(&mut h, 5000).map(|r| r.1), Some(ActionOutcome::Success));
        assert!((h.state().max_width - 0.0805).abs() < 1e-12);
    }
}
