//! One colour per estimator, shared by the plots and the recordings.

/// Colours (sRGB) by estimator position: blue, orange, green, red, then more.
pub const PALETTE: [[u8; 3]; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];

/// Colour of the truth (light grey: the Rerun viewer's background is dark).
pub const TRUTH: [u8; 3] = [225, 225, 225];

/// The colour of estimator `i`.
pub fn estimator_color(i: usize) -> [u8; 3] {
    PALETTE[i % PALETTE.len()]
}
