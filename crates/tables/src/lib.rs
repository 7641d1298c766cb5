//! estlab-tables
