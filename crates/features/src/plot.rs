//! The font every plot of the workspace writes its titles and axis labels with: DejaVu Sans,
//! cut down to the characters the plots print, shipped in `fixtures/fonts/` (licence beside
//! it) and compiled into the binary, so no plot needs a system font.
//!
//! Plotters (feature `ab_glyph`) draws text only with fonts registered under a family name;
//! [`register_font`] registers this one as [`FONT_FAMILY`] once per process, and a chart that
//! asks for `(FONT_FAMILY, size)` gets it.

use std::sync::OnceLock;

use crate::error::{Error, Result};

/// The family name plots ask for.
pub const FONT_FAMILY: &str = "sans-serif";

/// The font file's bytes (TrueType).
pub const FONT_TTF: &[u8] = include_bytes!("../../../fixtures/fonts/DejaVuSans-subset.ttf");

/// Registers [`FONT_TTF`] with plotters as [`FONT_FAMILY`] (normal style; the other styles fall
/// back to it). Idempotent and thread-safe; call it before drawing any text.
///
/// # Errors
/// [`Error::PlotFont`] if the embedded file is not a font plotters can read.
pub fn register_font() -> Result<()> {
    static REGISTERED: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(
                FONT_FAMILY,
                plotters::style::FontStyle::Normal,
                FONT_TTF,
            )
            .map_err(|_| "the embedded TrueType file was refused".to_string())
        })
        .clone()
        .map_err(|reason| Error::PlotFont { reason })
}

/// Draws a chart's legend the way every plot of the workspace does: the series' labels in
/// [`FONT_FAMILY`] 12 on a translucent white box with a light grey border, upper right.
///
/// # Errors
/// Plotters' drawing error, as text.
pub fn draw_legend<'a, DB, CT>(
    chart: &mut plotters::chart::ChartContext<'a, DB, CT>,
) -> std::result::Result<(), String>
where
    DB: plotters::prelude::DrawingBackend + 'a,
    CT: plotters::coord::CoordTranslate,
{
    use plotters::prelude::*;
    chart
        .configure_series_labels()
        .label_font((FONT_FAMILY, 12))
        .background_style(WHITE.mix(0.8))
        .border_style(RGBColor(200, 200, 200))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use plotters::prelude::*;

    #[test]
    fn the_font_registers_and_draws_text() {
        register_font().unwrap();
        register_font().unwrap();
        let (w, h) = (120u32, 40u32);
        let mut pixels = vec![255u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut pixels, (w, h)).into_drawing_area();
            root.draw_text(
                "Step 10",
                &(FONT_FAMILY, 20).into_font().color(&BLACK),
                (4, 8),
            )
            .unwrap();
            root.present().unwrap();
        }
        let dark = pixels.chunks(3).filter(|p| p[0] < 128).count();
        assert!(dark > 50, "{dark} dark pixels");
    }
}
