//! PNG copies of the SVG figures, rendered with `resvg` (pure Rust) and the bundled DejaVu Sans
//! (assets/fonts, Bitstream Vera licence), so that a machine without any installed font still
//! renders every label.

use std::sync::{Arc, OnceLock};

use resvg::tiny_skia::{Pixmap, Transform};
use resvg::usvg::{fontdb, Options, Tree};

use super::PlotError;

/// DejaVu Sans, the family every `sans-serif` text of the figures resolves to.
const FONT_REGULAR: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");
/// DejaVu Sans Bold, for the titles and legend headings.
const FONT_BOLD: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans-Bold.ttf");

/// The font database with the bundled fonts only: system fonts are not loaded, so the PNGs are
/// the same on every machine (and loading them would cost time on every run).
fn fonts() -> Arc<fontdb::Database> {
    static DB: OnceLock<Arc<fontdb::Database>> = OnceLock::new();
    DB.get_or_init(|| {
        let mut db = fontdb::Database::new();
        db.load_font_data(FONT_REGULAR.to_vec());
        db.load_font_data(FONT_BOLD.to_vec());
        db.set_sans_serif_family("DejaVu Sans");
        Arc::new(db)
    })
    .clone()
}

/// Renders an SVG document to PNG bytes at its own pixel size (white background, as drawn).
pub fn svg_to_png(svg: &str) -> Result<Vec<u8>, PlotError> {
    let options = Options {
        fontdb: fonts(),
        font_family: "DejaVu Sans".to_string(),
        ..Options::default()
    };
    let tree = Tree::from_str(svg, &options)
        .map_err(|e| PlotError::Plot(format!("cannot parse the SVG for the PNG: {e}")))?;
    let size = tree.size().to_int_size();
    let mut pixmap = Pixmap::new(size.width(), size.height()).ok_or_else(|| {
        PlotError::Plot(format!(
            "cannot allocate a {}x{} PNG",
            size.width(),
            size.height()
        ))
    })?;
    resvg::render(&tree, Transform::identity(), &mut pixmap.as_mut());
    pixmap
        .encode_png()
        .map_err(|e| PlotError::Plot(format!("cannot encode the PNG: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_renders_with_the_bundled_font() {
        let svg = r#"<svg xmlns="http://www.w3.org/2000/svg" width="200" height="60"><rect width="200" height="60" fill="white"/><text x="10" y="40" font-family="sans-serif" font-size="30">Fig. 1</text></svg>"#;
        let png = svg_to_png(svg).expect("png");
        let img = Pixmap::decode_png(&png).expect("decodes");
        assert_eq!((img.width(), img.height()), (200, 60));
        let dark = img
            .pixels()
            .iter()
            .filter(|p| p.red() < 100 && p.alpha() > 200)
            .count();
        // "Fig. 1" at 30 px covers a few hundred pixels; without a font nothing is drawn.
        assert!(
            dark > 150,
            "only {dark} dark pixels: the text did not render"
        );
    }

    #[test]
    fn invalid_svg_is_an_error() {
        assert!(matches!(svg_to_png("<svg"), Err(PlotError::Plot(_))));
    }
}
