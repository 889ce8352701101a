//! `netft` wire codec (filled by its issue).
