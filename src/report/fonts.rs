//! The fonts the figures' text is laid out in, and the width a text takes in them.
//!
//! plotters writes `font-family="sans-serif"` and leaves the layout to whoever renders the
//! SVG: a browser, or resvg for the PNG and PDF copies. Both find the system's sans-serif
//! font (Debian's DejaVu Sans here), so a title is measured by laying it out with resvg's
//! usvg in that font, not guessed from a character count.

use anyhow::{Result, anyhow};
use resvg::usvg;
use std::sync::{Arc, OnceLock};

/// The system's fonts (and `SAVO_FONT_DIR`'s), loaded once, with a sans-serif family that
/// exists: fontdb maps `sans-serif` to Arial unless told otherwise.
pub fn database() -> Result<Arc<usvg::fontdb::Database>> {
    static DATABASE: OnceLock<Result<Arc<usvg::fontdb::Database>, String>> = OnceLock::new();
    DATABASE
        .get_or_init(|| load().map(Arc::new))
        .clone()
        .map_err(|e| anyhow!(e))
}

fn load() -> Result<usvg::fontdb::Database, String> {
    let mut db = usvg::fontdb::Database::new();
    db.load_system_fonts();
    if let Some(dir) = std::env::var_os("SAVO_FONT_DIR") {
        db.load_fonts_dir(dir);
    }
    let families: Vec<String> = db
        .faces()
        .flat_map(|face| face.families.iter().map(|(name, _)| name.clone()))
        .collect();
    let sans = [
        "DejaVu Sans",
        "Liberation Sans",
        "Arial",
        "Noto Sans",
        "FreeSans",
    ]
    .into_iter()
    .find(|want| families.iter().any(|f| f == want))
    .map(str::to_string)
    .or_else(|| families.first().cloned());
    match sans {
        Some(family) => {
            db.set_sans_serif_family(family);
            Ok(db)
        }
        None => Err(
            "no font found for the figures' text: install one (Debian: apt-get install \
             fonts-dejavu-core) or point SAVO_FONT_DIR at a folder of .ttf files"
                .into(),
        ),
    }
}

/// Width per em of a character where no font is installed: above DejaVu Sans's widest
/// lowercase average, so that an estimate errs toward wrapping.
const FALLBACK_EM_PER_CHAR: f32 = 0.65;

/// The width in pixels of `text` set in sans-serif at `px` (the SVG's `font-size`).
pub fn text_width(text: &str, px: f32) -> f32 {
    let estimate = text.chars().count() as f32 * px * FALLBACK_EM_PER_CHAR;
    let Ok(fontdb) = database() else {
        return estimate;
    };
    let svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"10\" height=\"10\"><text x=\"0\" \
         y=\"{px}\" font-family=\"sans-serif\" font-size=\"{px}\">{}</text></svg>",
        super::index::escape(text)
    );
    let options = usvg::Options {
        fontdb,
        ..usvg::Options::default()
    };
    usvg::Tree::from_str(&svg, &options)
        .ok()
        .and_then(|tree| widest_text(tree.root()))
        .unwrap_or(estimate)
}

/// The widest text box under `group`, in canvas coordinates.
fn widest_text(group: &usvg::Group) -> Option<f32> {
    group
        .children()
        .iter()
        .filter_map(|node| match node {
            usvg::Node::Text(text) => Some(text.abs_bounding_box().width()),
            usvg::Node::Group(inner) => widest_text(inner),
            _ => None,
        })
        .reduce(f32::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn widths_grow_with_the_text_and_its_size() {
        let short = text_width("Fig. 2", 18.0);
        let long = text_width(
            "Fig. 2: evaluation return, each method's main setting",
            18.0,
        );
        assert!(short > 20.0 && long > 5.0 * short, "{short} {long}");
        let double = text_width("Fig. 2", 36.0);
        assert!((double / short - 2.0).abs() < 0.05, "{short} {double}");
        // A narrow glyph run is narrower than a wide one of as many characters.
        assert!(text_width("iiiiiiii", 18.0) < text_width("WWWWWWWW", 18.0));
    }
}
