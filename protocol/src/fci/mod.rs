//! `fci` wire codec (filled by its issue).
