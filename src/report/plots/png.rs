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
    encode_opaque(&pixmap)
}

/// Encodes a pixmap drawn on an opaque background as an 8-bit RGB PNG with adaptive filtering
/// and the default deflate level (the strongest saves 0.1 % more for 15 % more time): the figures are mostly flat colour, so this makes them about
/// a third of tiny-skia's default RGBA encoding, which matters for a README or a repository that
/// keeps them. A pixel that is not opaque (an SVG without a background) keeps the alpha channel.
fn encode_opaque(pixmap: &Pixmap) -> Result<Vec<u8>, PlotError> {
    let opaque = pixmap.pixels().iter().all(|p| p.alpha() == 255);
    let (color, data): (png::ColorType, Vec<u8>) = if opaque {
        let mut rgb = Vec::with_capacity(pixmap.pixels().len() * 3);
        for p in pixmap.pixels() {
            rgb.extend_from_slice(&[p.red(), p.green(), p.blue()]);
        }
        (png::ColorType::Rgb, rgb)
    } else {
        // tiny-skia stores premultiplied colour; PNG wants it straight.
        let mut rgba = Vec::with_capacity(pixmap.pixels().len() * 4);
        for p in pixmap.pixels() {
            let c = p.demultiply();
            rgba.extend_from_slice(&[c.red(), c.green(), c.blue(), c.alpha()]);
        }
        (png::ColorType::Rgba, rgba)
    };
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, pixmap.width(), pixmap.height());
    encoder.set_color(color);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_compression(png::Compression::Default);
    encoder.set_adaptive_filter(png::AdaptiveFilterType::Adaptive);
    let encode_error =
        |e: png::EncodingError| PlotError::Plot(format!("cannot encode the PNG: {e}"));
    let mut writer = encoder.write_header().map_err(encode_error)?;
    writer.write_image_data(&data).map_err(encode_error)?;
    writer.finish().map_err(encode_error)?;
    Ok(out)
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
    fn opaque_figures_are_rgb_and_transparent_ones_keep_alpha() {
        let opaque = r#"<svg xmlns="http://www.w3.org/2000/svg" width="40" height="20"><rect width="40" height="20" fill="white"/><rect width="20" height="20" fill="rgb(200,0,0)"/></svg>"#;
        let png = svg_to_png(opaque).expect("png");
        // IHDR colour type (byte 25): 2 = RGB, 6 = RGBA.
        assert_eq!(png[25], 2);
        let img = Pixmap::decode_png(&png).expect("decodes");
        let p = img.pixel(5, 5).expect("pixel");
        assert_eq!((p.red(), p.green(), p.blue(), p.alpha()), (200, 0, 0, 255));
        let clear = r#"<svg xmlns="http://www.w3.org/2000/svg" width="40" height="20"><rect width="20" height="20" fill="rgb(200,0,0)" fill-opacity="0.5"/></svg>"#;
        let png = svg_to_png(clear).expect("png");
        assert_eq!(png[25], 6);
        let img = Pixmap::decode_png(&png).expect("decodes");
        let p = img.pixel(5, 5).expect("pixel").demultiply();
        assert!((i32::from(p.red()) - 200).abs() <= 2 && (i32::from(p.alpha()) - 128).abs() <= 2);
        assert_eq!(img.pixel(30, 5).expect("pixel").alpha(), 0);
    }

    #[test]
    fn invalid_svg_is_an_error() {
        assert!(matches!(svg_to_png("<svg"), Err(PlotError::Plot(_))));
    }
}
