//! The emulated world that every device emulator reads from and writes to, and the
//! hardware-in-the-loop scenarios run over the real wires on localhost.

pub mod closed_loop_transport;
pub mod plug;
pub mod world;
