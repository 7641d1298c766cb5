//! estlab-recording
