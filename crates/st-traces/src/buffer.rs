//! The observation ring buffer: the last b frames with their depth maps.
