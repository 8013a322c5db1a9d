//! A figure's title laid out to fit its canvas: kept on one line where it fits, else a little
//! smaller, else wrapped at spaces, each line measured in the font that will draw it
//! ([`super::fonts`]). The canvas is sized around the title, so a wrapped title takes no room
//! from the panels.

use super::fonts::text_width;
use anyhow::Result;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// plotters-svg writes a font's size divided by this (`font-size="{size / 1.24}"`).
const SVG_FONT_SCALE: f64 = 1.24;
/// Room kept clear on each side of a title line, in pixels.
const SIDE_PX: f32 = 10.0;
/// Room above the first line and below the last.
const PAD_PX: u32 = 6;

/// A title's lines and the size they are set at.
#[derive(Debug, Clone, PartialEq)]
pub struct Title {
    pub lines: Vec<String>,
    /// plotters' font size (the SVG's `font-size` is this over `SVG_FONT_SCALE`).
    pub size: f64,
}

impl Title {
    /// `text` at plotters' font size `size` fitted to a canvas `width` pixels wide: one line
    /// at full size, or at 90%; else two lines at full size or at 90%, three at 90%; else as
    /// many lines at 80% as it takes (a word wider than the canvas broken between letters).
    pub fn fit(text: &str, size: f64, width: u32) -> Self {
        let room = (width as f32 - 2.0 * SIDE_PX).max(1.0);
        for (most_lines, scale) in [(1, 1.0), (1, 0.9), (2, 1.0), (2, 0.9), (3, 0.9)] {
            let size = size * scale;
            let lines = wrap(text, svg_px(size), room);
            if lines.len() <= most_lines && lines.iter().all(|l| fits(l, size, room)) {
                return Self { lines, size };
            }
        }
        let size = size * 0.8;
        let lines = wrap(text, svg_px(size), room)
            .into_iter()
            .flat_map(|line| break_letters(&line, svg_px(size), room))
            .collect();
        Self { lines, size }
    }

    fn line_px(&self) -> u32 {
        (svg_px(self.size) * 1.25).ceil() as u32
    }

    /// The pixels the title takes at the top of its canvas.
    pub fn height(&self) -> u32 {
        2 * PAD_PX + self.line_px() * self.lines.len() as u32
    }

    /// Draws the title centred at the top of `area`; returns the area under it.
    pub fn draw<'b>(
        &self,
        area: &DrawingArea<SVGBackend<'b>, Shift>,
    ) -> Result<DrawingArea<SVGBackend<'b>, Shift>> {
        let centre = area.dim_in_pixel().0 as i32 / 2;
        let font = TextStyle::from(("sans-serif", self.size).into_font())
            .pos(Pos::new(HPos::Center, VPos::Top));
        for (i, line) in self.lines.iter().enumerate() {
            let top = (PAD_PX + self.line_px() * i as u32) as i32;
            area.draw(&Text::new(line.clone(), (centre, top), font.clone()))?;
        }
        Ok(area.margin(self.height(), 0, 0, 0))
    }
}

/// The SVG's `font-size` for plotters' `size`.
fn svg_px(size: f64) -> f32 {
    (size / SVG_FONT_SCALE) as f32
}

fn fits(line: &str, size: f64, room: f32) -> bool {
    text_width(line, svg_px(size)) <= room
}

/// `text` in lines no wider than `room` at `px`, broken at spaces; a word wider than `room`
/// stays whole on its own line.
fn wrap(text: &str, px: f32, room: f32) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    for word in text.split_whitespace() {
        match lines.last_mut() {
            Some(line) if text_width(&format!("{line} {word}"), px) <= room => {
                line.push(' ');
                line.push_str(word);
            }
            _ => lines.push(word.to_string()),
        }
    }
    lines
}

/// `line` cut between letters into pieces no wider than `room` (itself where it fits).
fn break_letters(line: &str, px: f32, room: f32) -> Vec<String> {
    let mut pieces = vec![String::new()];
    for ch in line.chars() {
        let last = pieces.last_mut().expect("one piece at least");
        let longer = format!("{last}{ch}");
        if !last.is_empty() && text_width(&longer, px) > room {
            pieces.push(ch.to_string());
        } else {
            *last = longer;
        }
    }
    pieces
}

#[cfg(test)]
mod tests {
    use super::*;

    const LONG: &str = "Fig. 2: evaluation return, each method's main setting";

    #[test]
    fn a_title_that_fits_stays_one_line_at_its_size() {
        let title = Title::fit("Fig. 2", 22.0, 460);
        assert_eq!(title, Title::fit("Fig. 2", 22.0, 4600));
        assert_eq!((title.lines.len(), title.size), (1, 22.0));
    }

    #[test]
    fn a_wide_title_shrinks_or_wraps_and_every_line_fits() {
        for width in [1600, 460, 300, 160, 60] {
            let title = Title::fit(LONG, 22.0, width);
            let room = width as f32 - 2.0 * SIDE_PX;
            for line in &title.lines {
                let w = text_width(line, svg_px(title.size));
                assert!(w <= room, "{width}: {line:?} is {w} px");
            }
            assert_eq!(
                title.lines.concat().replace(' ', ""),
                LONG.replace(' ', ""),
                "{width}: every letter kept"
            );
            if width == 1600 {
                assert_eq!(title.lines, [LONG]);
            }
            if width <= 460 {
                assert!(title.lines.len() > 1 || title.size < 22.0, "{title:?}");
            }
        }
        // Wrapping makes room for itself.
        assert!(Title::fit(LONG, 22.0, 300).height() > Title::fit(LONG, 22.0, 1600).height());
    }
}
