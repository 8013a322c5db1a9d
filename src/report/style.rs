//! One look per method across every figure: a colour from a ten-colour palette (Tableau 10,
//! in registry order) and a dash pattern for each further five methods (solid, dashed, dotted,
//! long dashes), so that twenty methods stay apart, in colour and in print. A method's other
//! settings in one task (other K, another summarizer) keep its colour, darker or lighter, with
//! a dash pattern of their own.

use crate::catalog::Catalog;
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

/// How far a method's other settings shade its colour: the first set for the first ten
/// methods, the second for the ten that reuse their colours.
const SHADES: [[f64; 3]; 2] = [[-0.35, 0.4, -0.6], [-0.2, 0.25, -0.5]];

/// How one line is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineStyle {
    pub color: RGBColor,
    /// Dash and gap lengths in pixels; `None` for a solid line.
    pub dash: Option<(u32, u32)>,
}

impl LineStyle {
    /// The style of `method` in every figure; unknown names get a grey dotted line.
    pub fn of_method(catalog: &Catalog, method: &str) -> Self {
        match catalog.methods().iter().position(|m| m.name == method) {
            Some(i) => Self::of_registered(i),
            None => Self {
                color: RGBColor(90, 90, 90),
                dash: Some((2, 3)),
            },
        }
    }

    /// The look of `method`'s `n`th other setting in a task (`n` from 1; 0 is its main
    /// setting, [`Self::of_method`]): the method's colour shaded toward black or white and a
    /// dash pattern, so that twelve settings of one method all differ, and none takes the
    /// look of another method.
    pub fn of_variant(catalog: &Catalog, method: &str, n: usize) -> Self {
        match catalog.methods().iter().position(|m| m.name == method) {
            Some(i) => Self::variant_of_registered(i, n),
            None => Self::of_method(catalog, method).variant(&SHADES[0], n),
        }
    }

    /// The `n`th other setting of the `i`th registered method. Methods ten apart share a
    /// colour, so they shade it by different amounts.
    fn variant_of_registered(i: usize, n: usize) -> Self {
        let shades = &SHADES[i / PALETTE.len() % SHADES.len()];
        Self::of_registered(i).variant(shades, n)
    }

    /// This look's `n`th variant: shaded by one of `shades`, with a dash pattern.
    fn variant(self, shades: &[f64; 3], n: usize) -> Self {
        const DASHES: [Option<(u32, u32)>; 4] = [Some((8, 4)), Some((2, 3)), Some((14, 4)), None];
        if n == 0 {
            return self;
        }
        let (dash, shade) = (
            (n - 1) % DASHES.len(),
            (n - 1) / DASHES.len() % shades.len(),
        );
        Self {
            color: shaded(self.color, shades[shade]),
            dash: DASHES[dash],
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

/// `color` moved toward white (`by` > 0) or black (`by` < 0) by the fraction `|by|`.
fn shaded(color: RGBColor, by: f64) -> RGBColor {
    let toward = if by > 0.0 { 255.0 } else { 0.0 };
    let move_ = |c: u8| (f64::from(c) + (toward - f64::from(c)) * by.abs()).round() as u8;
    RGBColor(move_(color.0), move_(color.1), move_(color.2))
}

/// Whether `color` is `method`'s colour or one of its shades ([`LineStyle::of_variant`]).
pub fn is_shade_of(catalog: &Catalog, color: RGBColor, method: &str) -> bool {
    (0..=12).any(|n| LineStyle::of_variant(catalog, method, n).color == color)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_method_has_its_own_look() {
        // The built-in methods and those a program adds (`Catalog::builder`), up to twenty.
        let catalog = Catalog::builtin();
        assert!(
            catalog.methods().iter().len() <= 20,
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
        let savo = catalog.method_rank("savo");
        assert_eq!(
            LineStyle::of_method(&catalog, "savo"),
            LineStyle::of_registered(savo)
        );
    }

    #[test]
    fn a_methods_settings_keep_its_colour_family_and_differ_from_every_other_look() {
        // Twenty methods, as many as have looks: the built-in ones and those a program adds.
        let mut looks: Vec<(String, LineStyle)> = Vec::new();
        for i in 0..20 {
            for n in 0..=12 {
                let look = LineStyle::variant_of_registered(i, n);
                if let Some((other, _)) = looks.iter().find(|(_, l)| *l == look) {
                    panic!("method {i} setting {n} looks like {other}");
                }
                looks.push((format!("method {i} setting {n}"), look));
            }
        }
        let catalog = Catalog::builtin();
        let c = &catalog;
        for method in catalog.methods().names() {
            let look = |n| LineStyle::of_variant(c, method, n);
            assert!((0..=12).all(|n| is_shade_of(c, look(n).color, method)));
        }
        assert_eq!(
            LineStyle::of_variant(c, "savo", 0),
            LineStyle::of_method(c, "savo")
        );
        assert!(!is_shade_of(
            c,
            LineStyle::of_method(c, "td3").color,
            "savo"
        ));
    }
}
