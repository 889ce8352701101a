//! `xbus` wire codec (filled by its issue).
