//! One look per method across every figure: a colour from a ten-colour palette (Tableau 10,
//! in registry order) and a dash pattern for each further five methods (solid, dashed, dotted,
//! long dashes), so that twenty methods stay apart, in colour and in print.

use crate::agent::entries;
use plotters::prelude::*;

/// Tableau 10: distinguishable, and the matplotlib default the paper's figures use.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// How one line is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineStyle {
    pub color: RGBColor,
    /// Dash and gap lengths in pixels; `None` for a solid line.
    pub dash: Option<(u32, u32)>,
}

impl LineStyle {
    /// The `i`th of a sequence of lines with no method identity (variants of one method).
    pub fn nth(i: usize) -> Self {
        Self {
            color: PALETTE[i % PALETTE.len()],
            dash: (i / PALETTE.len() % 2 == 1).then_some((8, 4)),
        }
    }

    /// The style of `method` in every figure; unknown names get a grey dotted line.
    pub fn of_method(method: &str) -> Self {
        match entries().iter().position(|m| m.name == method) {
            Some(i) => Self::of_registered(i),
            None => Self {
                color: RGBColor(90, 90, 90),
                dash: Some((2, 3)),
            },
        }
    }

    /// The look of the `i`th registered method: its colour cycles through the palette and its
    /// dash pattern changes every five methods, so the first twenty looks all differ.
    fn of_registered(i: usize) -> Self {
        const DASHES: [Option<(u32, u32)>; 4] = [None, Some((8, 4)), Some((2, 3)), Some((14, 4))];
        Self {
            color: PALETTE[i % PALETTE.len()],
            dash: DASHES[i / 5 % DASHES.len()],
        }
    }

    /// Draws a polyline in this style.
    pub fn path<DB: DrawingBackend, CT: plotters::coord::CoordTranslate>(
        &self,
        chart: &mut ChartContext<'_, DB, CT>,
        points: Vec<CT::From>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
    where
        CT::From: Clone + 'static,
    {
        let style = self.color.stroke_width(2);
        match self.dash {
            Some((dash, gap)) => chart
                .draw_series(DashedLineSeries::new(points, dash, gap, style))
                .map(|_| ()),
            None => chart
                .draw_series(LineSeries::new(points, style))
                .map(|_| ()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_method_has_its_own_look() {
        // The registered methods and those a program adds (`agent::register`), up to twenty.
        assert!(
            entries().len() <= 20,
            "more methods than looks: add dash patterns"
        );
        let looks: Vec<LineStyle> = (0..20).map(LineStyle::of_registered).collect();
        for (i, a) in looks.iter().enumerate() {
            for (j, b) in looks.iter().enumerate().skip(i + 1) {
                assert!(a != b, "methods {i} and {j} share a look: {a:?}");
            }
        }
        // The first ten, the paper's methods, differ in colour alone.
        for (i, a) in looks[..10].iter().enumerate() {
            assert!(looks[i + 1..10].iter().all(|b| a.color != b.color));
        }
        let savo = entries().iter().position(|m| m.name == "savo").unwrap();
        assert_eq!(LineStyle::of_method("savo"), LineStyle::of_registered(savo));
    }
}
