//! What the figures share: the plot frame (margins, label areas), equal-aspect map ranges,
//! the palette, axis styling and the conversion of plotters errors.
//!
//! Maps use plotters' Cartesian 2-D charts with **east** on the horizontal axis and **north**
//! on the vertical one (`(e, n) = (y, x)` of a world NED point), and ranges chosen so that one
//! metre spans the same number of pixels on both axes.

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::ReportError;

/// Outer margin of every chart, px.
pub const MARGIN: u32 = 14;
/// Height of the x-axis label area (tick labels + axis title), px.
pub const X_LABEL_AREA: u32 = 46;
/// Width of the y-axis label area, px.
pub const Y_LABEL_AREA: u32 = 66;

/// Font family of all figure text: the platform's sans-serif (no web fonts).
pub const FONT: &str = "sans-serif";

/// Estimate series (blue).
pub const BLUE: RGBColor = RGBColor(37, 99, 235);
/// Truth series (near black).
pub const INK: RGBColor = RGBColor(17, 24, 39);
/// Telemetry series (orange).
pub const ORANGE: RGBColor = RGBColor(234, 88, 12);
/// Second estimate series (purple).
pub const PURPLE: RGBColor = RGBColor(147, 51, 234);
/// Grid lines.
pub const GRID: RGBColor = RGBColor(229, 231, 235);
/// Fine grid lines.
pub const GRID_FINE: RGBColor = RGBColor(243, 244, 246);
/// Axis text.
pub const AXIS_TEXT: RGBColor = RGBColor(75, 85, 99);
/// Site markers on the DEM.
pub const SITE: RGBColor = RGBColor(249, 115, 22);
/// The rover on the DEM.
pub const ROVER: RGBColor = RGBColor(220, 38, 38);
/// Path colours on the DEM, cycled per path label.
pub const PATH_COLORS: [RGBColor; 4] = [
    RGBColor(250, 204, 21),
    RGBColor(34, 211, 238),
    RGBColor(232, 121, 249),
    RGBColor(163, 230, 53),
];
/// Feasible cells on the DEM (RGBA, alpha of the overlay).
pub const FEASIBLE_RGBA: [u8; 4] = [22, 163, 74, 80];

/// Converts any plotters error into a report error.
pub fn plot_err<E: std::fmt::Display>(e: E) -> ReportError {
    ReportError::Plot(e.to_string())
}

/// A CSS colour `#rrggbb` of a palette entry (for HTML legends).
pub fn css(c: RGBColor) -> String {
    format!("#{:02x}{:02x}{:02x}", c.0, c.1, c.2)
}

/// The plotting area (inside margins and label areas) of a `width × height` chart, px.
#[cfg(test)]
pub fn plot_area(width: u32, height: u32) -> (u32, u32) {
    (
        width.saturating_sub(2 * MARGIN + Y_LABEL_AREA),
        height.saturating_sub(2 * MARGIN + X_LABEL_AREA),
    )
}

/// The chart size whose plotting area is `pw × ph`.
pub fn chart_size(pw: u32, ph: u32) -> (u32, u32) {
    (
        pw + 2 * MARGIN + Y_LABEL_AREA,
        ph + 2 * MARGIN + X_LABEL_AREA,
    )
}

/// Bounds `(min, max)` of the horizontal and vertical axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Horizontal axis (east, m).
    pub h: (f64, f64),
    /// Vertical axis (north, m).
    pub v: (f64, f64),
}

impl Bounds {
    /// Bounds of finite points `(h, v)`; `None` without any.
    pub fn of(points: impl IntoIterator<Item = (f64, f64)>) -> Option<Bounds> {
        let mut b: Option<Bounds> = None;
        for (h, v) in points {
            if !(h.is_finite() && v.is_finite()) {
                continue;
            }
            b = Some(match b {
                None => Bounds {
                    h: (h, h),
                    v: (v, v),
                },
                Some(b) => Bounds {
                    h: (b.h.0.min(h), b.h.1.max(h)),
                    v: (b.v.0.min(v), b.v.1.max(v)),
                },
            });
        }
        b
    }

    /// Grows each side by `frac` of the larger span (at least `min_pad`).
    pub fn padded(self, frac: f64, min_pad: f64) -> Bounds {
        let span = (self.h.1 - self.h.0).max(self.v.1 - self.v.0);
        let p = (span * frac).max(min_pad);
        Bounds {
            h: (self.h.0 - p, self.h.1 + p),
            v: (self.v.0 - p, self.v.1 + p),
        }
    }

    /// Grows the bounds about their centre so that `pw × ph` pixels show the same metres per
    /// pixel on both axes.
    pub fn equal_aspect(self, pw: u32, ph: u32) -> Bounds {
        let (sh, sv) = (self.h.1 - self.h.0, self.v.1 - self.v.0);
        let scale = (sh / f64::from(pw.max(1))).max(sv / f64::from(ph.max(1))); // m per px
        let (ch, cv) = ((self.h.0 + self.h.1) / 2.0, (self.v.0 + self.v.1) / 2.0);
        let (hh, hv) = (scale * f64::from(pw) / 2.0, scale * f64::from(ph) / 2.0);
        Bounds {
            h: (ch - hh, ch + hh),
            v: (cv - hv, cv + hv),
        }
    }

    /// The larger of the two spans, m.
    pub fn extent(&self) -> f64 {
        (self.h.1 - self.h.0).max(self.v.1 - self.v.0)
    }
}

/// Tick label text: the fewest decimals (at most 2) that show `v` to 1e-6 of the axis span.
pub fn tick_label(v: f64, span: f64) -> String {
    let tol = 1e-6 * span.abs().max(1e-9);
    let d = (0..=2)
        .find(|d| {
            let p = 10f64.powi(*d);
            ((v * p).round() / p - v).abs() <= tol
        })
        .unwrap_or(2);
    crate::text::num(Some(v), d as usize)
}

/// The axis style shared by all charts: light grid, grey tick labels, titled axes.
pub fn style_mesh<DB: DrawingBackend>(
    chart: &mut ChartContext<
        '_,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    x_desc: &str,
    y_desc: &str,
    b: Bounds,
    grid: bool,
) -> Result<(), ReportError> {
    let (sh, sv) = (b.h.1 - b.h.0, b.v.1 - b.v.0);
    let xf = move |v: &f64| tick_label(*v, sh);
    let yf = move |v: &f64| tick_label(*v, sv);
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(x_desc)
        .y_desc(y_desc)
        .x_labels(8)
        .y_labels(8)
        .x_label_formatter(&xf)
        .y_label_formatter(&yf)
        .label_style((FONT, 15).into_font().color(&AXIS_TEXT))
        .axis_desc_style((FONT, 16).into_font().color(&AXIS_TEXT))
        .axis_style(RGBColor(156, 163, 175))
        .bold_line_style(GRID)
        .light_line_style(GRID_FINE);
    if !grid {
        mesh.disable_mesh();
    }
    mesh.draw().map_err(plot_err)
}

/// A text style anchored at its centre.
pub fn centered(size: u32, color: RGBColor, bold: bool) -> TextStyle<'static> {
    let font = if bold {
        (FONT, size).into_font().style(FontStyle::Bold)
    } else {
        (FONT, size).into_font()
    };
    font.color(&color).pos(Pos::new(HPos::Center, VPos::Center))
}

/// Adds `role="img"` and an accessible label to the root `<svg>` element.
pub fn label_svg(svg: &str, label: &str) -> String {
    match svg.find("<svg ") {
        Some(i) => format!(
            "{}<svg role=\"img\" aria-label=\"{}\" {}",
            &svg[..i],
            crate::text::esc(label),
            &svg[i + 5..]
        ),
        None => svg.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plot_area_matches_plotters() {
        let (w, h) = chart_size(500, 300);
        let mut svg = String::new();
        let (pw, ph) = {
            let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
            let chart = ChartBuilder::on(&root)
                .margin(MARGIN)
                .x_label_area_size(X_LABEL_AREA)
                .y_label_area_size(Y_LABEL_AREA)
                .build_cartesian_2d(0.0..1.0, 0.0..1.0)
                .unwrap();
            let (xr, yr) = chart.plotting_area().get_pixel_range();
            (xr.end - xr.start, yr.end - yr.start)
        };
        assert_eq!((pw as u32, ph as u32), (500, 300));
        assert_eq!(plot_area(w, h), (500, 300));
    }

    #[test]
    fn tick_labels_drop_needless_decimals() {
        assert_eq!(tick_label(5.0, 20.0), "5");
        assert_eq!(tick_label(2.5, 20.0), "2.5");
        assert_eq!(tick_label(-0.25, 1.0), "-0.25");
        assert_eq!(tick_label(-0.0, 1.0), "0");
    }

    #[test]
    fn equal_aspect_gives_equal_metres_per_pixel() {
        let b = Bounds {
            h: (0.0, 10.0),
            v: (0.0, 2.0),
        }
        .equal_aspect(400, 300);
        let mh = (b.h.1 - b.h.0) / 400.0;
        let mv = (b.v.1 - b.v.0) / 300.0;
        assert!((mh - mv).abs() < 1e-12);
        assert!(b.h.0 <= 0.0 && b.h.1 >= 10.0 && b.v.0 <= 0.0 && b.v.1 >= 2.0);
    }
}
