//! The font embedded in the binary for plot text.
//!
//! Plots must render their titles, labels and tick numbers on a machine without any system fonts,
//! so DejaVu Sans (`assets/DejaVuSans.ttf`, Bitstream Vera / DejaVu licence in
//! `assets/DejaVuSans-LICENSE.txt`) is compiled in with `include_bytes!` and registered with
//! plotters' ab_glyph text renderer under the family name used by every text style of this module.

use std::sync::OnceLock;

use plotters::style::{register_font, FontStyle};

use super::DrawError;

/// The font family name the plot module draws all text with. It is plotters' default family, so
/// text drawn with a default style (e.g. legend entries) also finds the embedded font.
pub(crate) const FAMILY: &str = "sans-serif";

/// DejaVu Sans, regular.
static DEJAVU_SANS: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/DejaVuSans.ttf"
));

/// Registers the embedded font with plotters (once per process; later calls return the first
/// outcome). Registered only for [`FontStyle::Normal`]: plotters falls back to it for the other
/// styles.
pub(crate) fn ensure_registered() -> Result<(), DrawError> {
    static REGISTERED: OnceLock<Result<(), DrawError>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            register_font(FAMILY, FontStyle::Normal, DEJAVU_SANS).map_err(|_| DrawError::Font)
        })
        .clone()
}
