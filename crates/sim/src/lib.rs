//! estlab-sim
