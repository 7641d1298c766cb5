//! The names of the `rerun` umbrella crate that this crate uses, taken from
//! the SDK crates it is made of (`re_sdk`, `re_sdk_types`): `rerun::Scalars`,
//! `rerun::RecordingStream`, … read as in Rerun's documentation.

pub use re_sdk::log::TimeColumn;
pub use re_sdk::*;
pub use re_sdk_types::archetypes::*;
pub use re_sdk_types::components::{Color, Radius, TextLogLevel};
