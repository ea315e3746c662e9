//! Pyramidal Lucas–Kanade point tracker (Bouguet's method), in window and streaming modes.
