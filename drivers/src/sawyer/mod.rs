//! Sawyer-style UDP interface: the bridge's client and the robot emulator (filled below).
