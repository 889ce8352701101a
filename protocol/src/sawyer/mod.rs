//! `sawyer` wire codec (filled by its issue).
