//! Intera's enable / stop / error / e-stop semantics (RobotAssemblyState, robot_enable.py) as a
//! pure state machine, and a serde-friendly mirror of the wire's `RobotState`.

use protocol::sawyer::{EstopButton, EstopSource, RobotState};
use serde::{Deserialize, Serialize};

/// E-stop button state (Intera `estop_button`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub enum Button {
    /// Not pressed.
    #[default]
    Unpressed,
    /// Pressed.
    Pressed,
    /// Stop asserted by a non-user source.
    Unknown,
    /// Was pressed, now released; still stopped until reset.
    Released,
}

/// Who asserted the stop (Intera `estop_source`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub enum Source {
    /// No stop.
    #[default]
    None,
    /// The red button.
    User,
    /// Unknown (e.g. a software stop).
    Unknown,
    /// Motor controller: joint fault.
    Fault,
    /// Motor controller: engine request.
    Engine,
}

impl Button {
    fn to_wire(self) -> EstopButton {
        match self {
            Self::Unpressed => EstopButton::Unpressed,
            Self::Pressed => EstopButton::Pressed,
            Self::Unknown => EstopButton::Unknown,
            Self::Released => EstopButton::Released,
        }
    }
    fn from_wire(v: i32) -> Self {
        match EstopButton::try_from(v) {
            Ok(EstopButton::Pressed) => Self::Pressed,
            Ok(EstopButton::Released) => Self::Released,
            Ok(EstopButton::Unpressed) => Self::Unpressed,
            _ => Self::Unknown,
        }
    }
}

impl Source {
    fn to_wire(self) -> EstopSource {
        match self {
            Self::None => EstopSource::None,
            Self::User => EstopSource::User,
            Self::Unknown => EstopSource::Unknown,
            Self::Fault => EstopSource::Fault,
            Self::Engine => EstopSource::Engine,
        }
    }
    fn from_wire(v: i32) -> Self {
        match EstopSource::try_from(v) {
            Ok(EstopSource::None) => Self::None,
            Ok(EstopSource::User) => Self::User,
            Ok(EstopSource::Fault) => Self::Fault,
            Ok(EstopSource::Engine) => Self::Engine,
            _ => Self::Unknown,
        }
    }
}

/// The robot's assembly state (mirror of the wire's `RobotState`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub struct RobotStatus {
    /// Joints homed.
    pub homed: bool,
    /// Ready.
    pub ready: bool,
    /// Motors enabled.
    pub enabled: bool,
    /// An e-stop (button or software) is asserted; needs a reset.
    pub stopped: bool,
    /// An error is present (may be non-fatal while enabled).
    pub error: bool,
    /// Supply voltage low.
    pub low_voltage: bool,
    /// E-stop button.
    pub estop_button: Button,
    /// Stop source.
    pub estop_source: Source,
}

impl RobotStatus {
    /// To the wire message.
    pub fn to_wire(&self) -> RobotState {
        RobotState {
            homed: self.homed,
            ready: self.ready,
            enabled: self.enabled,
            stopped: self.stopped,
            error: self.error,
            low_voltage: self.low_voltage,
            estop_button: self.estop_button.to_wire() as i32,
            estop_source: self.estop_source.to_wire() as i32,
        }
    }

    /// From a (validated) wire message.
    pub fn from_wire(s: &RobotState) -> Self {
        Self {
            homed: s.homed,
            ready: s.ready,
            enabled: s.enabled,
            stopped: s.stopped,
            error: s.error,
            low_voltage: s.low_voltage,
            estop_button: Button::from_wire(s.estop_button),
            estop_source: Source::from_wire(s.estop_source),
        }
    }

    /// Whether the joints may move (enabled and not stopped).
    pub fn can_move(&self) -> bool {
        self.enabled && !self.stopped
    }
}

/// Why a request was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, thiserror::Error)]
pub enum Refusal {
    /// Enable while stopped (Intera's SDK resets first).
    #[error("enable refused: robot is stopped, reset first")]
    EnableWhileStopped,
    /// Reset while not stopped.
    #[error("reset ignored: robot is not stopped")]
    ResetWhileNotStopped,
    /// Reset while the button is still pressed.
    #[error("reset refused: e-stop button pressed")]
    ResetWhileButtonPressed,
}

/// The robot-side state machine.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RobotStateMachine {
    status: RobotStatus,
}

impl RobotStateMachine {
    /// A homed, ready robot, enabled or not.
    pub fn new(enabled: bool) -> Self {
        Self {
            status: RobotStatus {
                homed: true,
                ready: true,
                enabled,
                ..RobotStatus::default()
            },
        }
    }

    /// The current state.
    pub fn status(&self) -> RobotStatus {
        self.status
    }

    /// `/robot/set_super_enable true`: refused while stopped.
    pub fn enable(&mut self) -> Result<(), Refusal> {
        if self.status.stopped {
            return Err(Refusal::EnableWhileStopped);
        }
        self.status.enabled = true;
        Ok(())
    }

    /// `/robot/set_super_enable false`.
    pub fn disable(&mut self) {
        self.status.enabled = false;
    }

    /// `/robot/set_super_reset`: only while stopped and the button is not pressed; clears the
    /// stop and the error and leaves the robot disabled.
    pub fn reset(&mut self) -> Result<(), Refusal> {
        if !self.status.stopped {
            return Err(Refusal::ResetWhileNotStopped);
        }
        if self.status.estop_button == Button::Pressed {
            return Err(Refusal::ResetWhileButtonPressed);
        }
        self.status.stopped = false;
        self.status.error = false;
        self.status.enabled = false;
        self.status.estop_button = Button::Unpressed;
        self.status.estop_source = Source::None;
        Ok(())
    }

    /// `/robot/set_super_stop`: a software stop, like the button, needs a reset.
    pub fn software_stop(&mut self) {
        self.assert_stop(Button::Unknown, Source::Unknown);
    }

    /// The red button is pressed.
    pub fn press_estop(&mut self) {
        self.assert_stop(Button::Pressed, Source::User);
    }

    /// The red button is released: still stopped until a reset.
    pub fn release_estop(&mut self) {
        if self.status.estop_button == Button::Pressed {
            self.status.estop_button = Button::Released;
        }
    }

    /// A joint fault from the motor controller: stop with an error.
    pub fn joint_fault(&mut self) {
        self.assert_stop(Button::Unknown, Source::Fault);
        self.status.error = true;
    }

    /// A non-fatal error: `error` set, the robot stays enabled.
    pub fn set_nonfatal_error(&mut self, error: bool) {
        self.status.error = error;
    }

    fn assert_stop(&mut self, button: Button, source: Source) {
        self.status.stopped = true;
        self.status.enabled = false;
        self.status.estop_button = button;
        self.status.estop_source = source;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intera_enable_stop_reset_sequence() {
        let mut m = RobotStateMachine::new(false);
        assert!(!m.status().can_move());
        m.enable().unwrap();
        assert!(m.status().can_move());
        assert_eq!(m.reset(), Err(Refusal::ResetWhileNotStopped));

        m.press_estop();
        let s = m.status();
        assert!(s.stopped && !s.enabled);
        assert_eq!(
            (s.estop_button, s.estop_source),
            (Button::Pressed, Source::User)
        );
        assert_eq!(m.enable(), Err(Refusal::EnableWhileStopped));
        assert_eq!(m.reset(), Err(Refusal::ResetWhileButtonPressed));
        m.release_estop();
        assert_eq!(m.status().estop_button, Button::Released);
        assert!(m.status().stopped);
        m.reset().unwrap();
        let s = m.status();
        assert!(!s.stopped && !s.enabled && !s.error);
        assert_eq!(
            (s.estop_button, s.estop_source),
            (Button::Unpressed, Source::None)
        );
        m.enable().unwrap();

        m.joint_fault();
        assert!(m.status().error && m.status().stopped);
        assert_eq!(m.status().estop_source, Source::Fault);
        m.reset().unwrap();
        m.enable().unwrap();
        m.set_nonfatal_error(true);
        assert!(m.status().enabled && m.status().error);
        m.software_stop();
        assert_eq!(m.status().estop_button, Button::Unknown);
    }

    #[test]
    fn wire_round_trip() {
        let mut m = RobotStateMachine::new(true);
        m.joint_fault();
        let s = m.status();
        assert_eq!(RobotStatus::from_wire(&s.to_wire()), s);
        assert_eq!(s.to_wire().estop_source, EstopSource::Fault as i32);
    }
}
