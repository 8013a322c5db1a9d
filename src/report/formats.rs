//! PNG and PDF copies of the SVG figures (`report --format png,pdf`), for papers and slides.
//!
//! plotters draws every figure as SVG (what `index.html` shows); each copy is made from that
//! file's usvg tree, so the three formats show the same figure: resvg rasterizes it at twice
//! its size (2400 px wide for a 1200 px figure), svg2pdf writes it as vector PDF with its
//! fonts embedded. The text's fonts come from the system (Debian's `fonts-dejavu-core` here),
//! plus any folder named by `SAVO_FONT_DIR`.

use super::Figures;
use anyhow::{Context, Result, anyhow};
use resvg::{tiny_skia, usvg};
use std::path::{Path, PathBuf};

/// A file format `report` writes its figures in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Always written: `index.html` shows these.
    Svg,
    /// Raster, at twice the SVG's size.
    Png,
    /// Vector, fonts embedded.
    Pdf,
}

/// The formats written beside the SVG figures.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Copies {
    pub png: bool,
    pub pdf: bool,
}

impl Copies {
    pub fn of(formats: &[Format]) -> Self {
        Self {
            png: formats.contains(&Format::Png),
            pdf: formats.contains(&Format::Pdf),
        }
    }

    fn any(self) -> bool {
        self.png || self.pdf
    }
}

/// How much larger than the SVG the PNG copy is drawn.
const PNG_SCALE: f32 = 2.0;

/// Writes the `copies` of every SVG in `figures.written` beside it, recording each.
pub fn write_copies(figures: &mut Figures, copies: Copies) -> Result<()> {
    if !copies.any() {
        return Ok(());
    }
    let options = usvg::Options {
        fontdb: super::fonts::database()?,
        ..usvg::Options::default()
    };
    let svgs: Vec<PathBuf> = figures
        .written
        .iter()
        .filter(|p| p.extension().is_some_and(|e| e == "svg"))
        .cloned()
        .collect();
    for svg in svgs {
        let tree = parse(&svg, &options)?;
        if copies.png {
            figures.written(png(&tree, &svg)?);
        }
        if copies.pdf {
            figures.written(pdf(&tree, &svg)?);
        }
    }
    Ok(())
}

fn parse(svg: &Path, options: &usvg::Options) -> Result<usvg::Tree> {
    let data = std::fs::read(svg).with_context(|| format!("reading {}", svg.display()))?;
    usvg::Tree::from_data(&data, options).with_context(|| format!("parsing {}", svg.display()))
}

fn png(tree: &usvg::Tree, svg: &Path) -> Result<PathBuf> {
    let size = tree
        .size()
        .to_int_size()
        .scale_by(PNG_SCALE)
        .ok_or_else(|| anyhow!("{}: a figure of size 0 cannot be rasterized", svg.display()))?;
    let mut pixmap = tiny_skia::Pixmap::new(size.width(), size.height())
        .ok_or_else(|| anyhow!("{}: no pixmap of {size:?}", svg.display()))?;
    resvg::render(
        tree,
        tiny_skia::Transform::from_scale(PNG_SCALE, PNG_SCALE),
        &mut pixmap.as_mut(),
    );
    let path = svg.with_extension("png");
    pixmap
        .save_png(&path)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

fn pdf(tree: &usvg::Tree, svg: &Path) -> Result<PathBuf> {
    let bytes = svg2pdf::to_pdf(
        tree,
        svg2pdf::ConversionOptions::default(),
        svg2pdf::PageOptions::default(),
    )
    .map_err(|e| anyhow!("{}: converting to PDF: {e}", svg.display()))?;
    let path = svg.with_extension("pdf");
    std::fs::write(&path, bytes).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A figure of text alone: its copies show the text only if a font was found and used.
    const TEXT_ONLY: &str = r#"<svg xmlns="http://www.w3.org/2000/svg" width="200" height="40"><rect width="200" height="40" fill="white"/><text x="10" y="28" font-family="sans-serif" font-size="24" fill="black">return 1.1M</text></svg>"#;

    #[test]
    fn png_and_pdf_copies_carry_the_figures_text() {
        let dir = tempfile::tempdir().unwrap();
        let svg = dir.path().join("fig.svg");
        std::fs::write(&svg, TEXT_ONLY).unwrap();
        let mut figures = Figures::default();
        figures.written(svg.clone());
        write_copies(
            &mut figures,
            Copies::of(&[Format::Svg, Format::Png, Format::Pdf]),
        )
        .unwrap();
        assert_eq!(figures.names(), ["fig.svg", "fig.png", "fig.pdf"]);

        let png = tiny_skia::Pixmap::load_png(dir.path().join("fig.png")).unwrap();
        assert_eq!((png.width(), png.height()), (400, 80));
        let dark = png
            .pixels()
            .iter()
            .filter(|p| p.red() < 128 && p.alpha() == 255)
            .count();
        // The glyphs of 10 characters at 48 px cover a few thousand pixels; none without a font.
        assert!(dark > 1000, "{dark} dark pixels: the text was not drawn");

        let pdf = std::fs::read(dir.path().join("fig.pdf")).unwrap();
        assert!(pdf.starts_with(b"%PDF-"));
        let has = |needle: &[u8]| pdf.windows(needle.len()).any(|w| w == needle);
        assert!(has(b"/FontFile2") || has(b"/FontFile3"), "no font embedded");
    }

    #[test]
    fn svg_alone_writes_no_copies() {
        let mut figures = Figures::default();
        figures.written(PathBuf::from("/nonexistent/fig.svg"));
        write_copies(&mut figures, Copies::of(&[Format::Svg])).unwrap();
        assert_eq!(figures.names(), ["fig.svg"]);
    }
}
