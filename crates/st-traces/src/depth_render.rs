//! Drawing traces into a depth map (variants A, B, C).
