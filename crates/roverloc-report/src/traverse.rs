//! The traverse map: estimated rover positions with 2σ error ellipses, truth, telemetry and
//! an optional second estimate, on an equal-aspect east/north chart; and the per-station
//! table under it.
//!
//! # The ellipse
//! For a horizontal covariance `C = [[xx, xy], [xy, yy]]` (NED, m²) the 2σ ellipse is
//! `{p : (p − μ)ᵀ C⁻¹ (p − μ) = 4}` (Mahalanobis distance 2, 86.5 % of a 2-D Gaussian). Its
//! semi-axes are `2√λ₁`, `2√λ₂` (eigenvalues of `C`) along the eigenvectors, the major one at
//! `θ = ½·atan2(2xy, xx − yy)` from north towards east. Centimetre ellipses on a
//! tens-of-metres map are invisible, so they may be drawn exaggerated
//! ([`TraverseMap::ellipse_exaggeration`]); the legend states the factor.
//!
//! # Failure modes
//! Non-finite points are skipped; a covariance that is non-finite or not positive
//! semi-definite draws no ellipse (its table cell shows "–").

use plotters::prelude::*;

use crate::ReportError;
use crate::figure::{self, BLUE, Bounds, INK, ORANGE, PURPLE, plot_err};
use crate::html::{Legend, figure_block, table_wrap};
use crate::input::{Cov2, TraverseMap};
use crate::text::{esc, num};

/// Largest plot width of the map, px.
const PLOT_W: f64 = 700.0;
/// Largest plot height of the map, px.
const PLOT_H: f64 = 500.0;

/// Semi-axes `(a, b)` (m, 1σ) and the major-axis angle θ (rad from north towards east) of a
/// horizontal covariance; `None` for a non-finite or indefinite one.
pub fn ellipse_axes(c: &Cov2) -> Option<(f64, f64, f64)> {
    if !(c.xx.is_finite() && c.xy.is_finite() && c.yy.is_finite()) {
        return None;
    }
    let mean = 0.5 * (c.xx + c.yy);
    let d = (0.25 * (c.xx - c.yy).powi(2) + c.xy * c.xy).sqrt();
    let (l1, l2) = (mean + d, mean - d);
    let tol = 1e-12 * l1.abs().max(1e-300);
    if l1 < 0.0 || l2 < -tol {
        return None;
    }
    let theta = 0.5 * (2.0 * c.xy).atan2(c.xx - c.yy);
    Some((l1.sqrt(), l2.max(0.0).sqrt(), theta))
}

/// Points `(east, north)` of the `k`-σ ellipse around `centre` (`[x north, y east]`).
pub fn ellipse_points(
    centre: [f64; 2],
    axes: (f64, f64, f64),
    k: f64,
    n: usize,
) -> Vec<(f64, f64)> {
    let (a, b, th) = axes;
    let (s, c) = th.sin_cos();
    (0..=n)
        .map(|i| {
            let t = std::f64::consts::TAU * i as f64 / n as f64;
            let (u, v) = (k * a * t.cos(), k * b * t.sin());
            let x = centre[0] + c * u - s * v;
            let y = centre[1] + s * u + c * v;
            (y, x)
        })
        .collect()
}

/// The exaggeration of the 2σ ellipses: the given one, else 1 or a 1/2/5 × 10ⁿ factor that
/// makes the largest ellipse about 6 % of `extent`.
pub fn exaggeration(given: Option<f64>, largest_2sigma: f64, extent: f64) -> f64 {
    if let Some(f) = given.filter(|f| f.is_finite() && *f > 0.0) {
        return f;
    }
    if !(largest_2sigma > 0.0 && largest_2sigma.is_finite()) || largest_2sigma >= 0.01 * extent {
        return 1.0;
    }
    let target = 0.06 * extent / largest_2sigma;
    let p = 10f64.powf(target.log10().floor());
    [5.0, 2.0, 1.0]
        .into_iter()
        .map(|m| m * p)
        .find(|f| *f <= target)
        .unwrap_or(p)
        .max(1.0)
}

fn en(p: [f64; 2]) -> (f64, f64) {
    (p[1], p[0])
}

fn finite(p: [f64; 2]) -> bool {
    p[0].is_finite() && p[1].is_finite()
}

/// The traverse section (figure, legend and per-station table).
pub fn section(t: &TraverseMap) -> Result<String, ReportError> {
    let st = &t.stations;
    let all = st.iter().flat_map(|s| {
        [Some(s.estimate), s.truth, s.telemetry, s.second]
            .into_iter()
            .flatten()
            .map(en)
    });
    let raw = Bounds::of(all).unwrap_or(Bounds {
        h: (-1.0, 1.0),
        v: (-1.0, 1.0),
    });
    let axes: Vec<Option<(f64, f64, f64)>> = st
        .iter()
        .map(|s| s.covariance.as_ref().and_then(ellipse_axes))
        .collect();
    let largest = axes.iter().flatten().map(|a| 2.0 * a.0).fold(0.0, f64::max);
    let factor = exaggeration(t.ellipse_exaggeration, largest, raw.extent().max(1.0));
    let with_ellipses = Bounds::of(
        raw_points(&raw).into_iter().chain(
            st.iter()
                .zip(&axes)
                .filter_map(|(s, a)| a.map(|a| (s.estimate, a)))
                .flat_map(|(c, a)| ellipse_points(c, a, 2.0 * factor, 16)),
        ),
    )
    .unwrap_or(raw);
    let padded = with_ellipses.padded(0.08, 0.5);
    let (sh, sv) = (padded.h.1 - padded.h.0, padded.v.1 - padded.v.0);
    let s = (PLOT_W / sh).min(PLOT_H / sv);
    let (pw, ph) = (
        (sh * s).round().max(420.0) as u32,
        (sv * s).round().max(280.0) as u32,
    );
    let b = padded.equal_aspect(pw, ph);
    let (w, h) = figure::chart_size(pw, ph);

    let est_label = t
        .estimate_label
        .clone()
        .unwrap_or_else(|| "estimate".into());
    let mut legend = Legend::default();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut chart = ChartBuilder::on(&root)
            .margin(figure::MARGIN)
            .x_label_area_size(figure::X_LABEL_AREA)
            .y_label_area_size(figure::Y_LABEL_AREA)
            .build_cartesian_2d(b.h.0..b.h.1, b.v.0..b.v.1)
            .map_err(plot_err)?;
        figure::style_mesh(&mut chart, "East y (m)", "North x (m)", b, true)?;

        let tele: Vec<(f64, f64)> = st
            .iter()
            .filter_map(|s| s.telemetry)
            .filter(|p| finite(*p))
            .map(en)
            .collect();
        if !tele.is_empty() {
            let style = ORANGE.stroke_width(2);
            chart
                .draw_series(DashedLineSeries::new(tele.clone(), 6, 4, style))
                .map_err(plot_err)?;
            chart
                .draw_series(tele.iter().map(|p| {
                    EmptyElement::at(*p) + Rectangle::new([(-3, -3), (3, 3)], ORANGE.filled())
                }))
                .map_err(plot_err)?;
            legend.line(
                t.telemetry_label
                    .as_deref()
                    .unwrap_or("telemetry (dead reckoning)"),
                ORANGE,
                true,
            );
        }
        let truth: Vec<(f64, f64)> = st
            .iter()
            .filter_map(|s| s.truth)
            .filter(|p| finite(*p))
            .map(en)
            .collect();
        if !truth.is_empty() {
            chart
                .draw_series(LineSeries::new(
                    truth.clone(),
                    INK.mix(0.55).stroke_width(1),
                ))
                .map_err(plot_err)?;
            chart
                .draw_series(
                    truth
                        .iter()
                        .map(|p| Circle::new(*p, 6, INK.stroke_width(2))),
                )
                .map_err(plot_err)?;
            legend.marker("truth", INK, "ring");
        }
        let second: Vec<(f64, f64)> = st
            .iter()
            .filter_map(|s| s.second)
            .filter(|p| finite(*p))
            .map(en)
            .collect();
        if !second.is_empty() {
            chart
                .draw_series(LineSeries::new(
                    second.clone(),
                    PURPLE.mix(0.7).stroke_width(1),
                ))
                .map_err(plot_err)?;
            chart
                .draw_series(
                    second
                        .iter()
                        .map(|p| Cross::new(*p, 5, PURPLE.stroke_width(2))),
                )
                .map_err(plot_err)?;
            legend.marker(
                t.second_label.as_deref().unwrap_or("second estimate"),
                PURPLE,
                "cross",
            );
        }
        let mut any_ellipse = false;
        for (s, a) in st.iter().zip(&axes) {
            if let (Some(a), true) = (a, finite(s.estimate)) {
                let pts = ellipse_points(s.estimate, *a, 2.0 * factor, 72);
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        pts.clone(),
                        BLUE.mix(0.14).filled(),
                    )))
                    .map_err(plot_err)?;
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        pts,
                        BLUE.mix(0.8).stroke_width(1),
                    )))
                    .map_err(plot_err)?;
                any_ellipse = true;
            }
        }
        let est: Vec<(f64, f64)> = st
            .iter()
            .map(|s| s.estimate)
            .filter(|p| finite(*p))
            .map(en)
            .collect();
        chart
            .draw_series(LineSeries::new(est.clone(), BLUE.stroke_width(2)))
            .map_err(plot_err)?;
        chart
            .draw_series(est.iter().map(|p| Circle::new(*p, 4, BLUE.filled())))
            .map_err(plot_err)?;
        legend.marker(&est_label, BLUE, "dot");
        if any_ellipse {
            let label = if factor == 1.0 {
                "2σ ellipse (true scale)".to_string()
            } else {
                format!("2σ ellipse, drawn ×{}", num(Some(factor), 0))
            };
            legend.marker(&label, BLUE, "ellipse");
        }
        let font = (figure::FONT, 16)
            .into_font()
            .style(FontStyle::Bold)
            .color(&INK);
        chart
            .draw_series(st.iter().filter(|s| finite(s.estimate)).map(|s| {
                EmptyElement::at(en(s.estimate)) + Text::new(s.name.clone(), (8, -20), font.clone())
            }))
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    let svg = figure::label_svg(&svg, "Traverse map: estimated rover positions, north up");
    let caption = format!(
        "Rover position per station in the world frame (NED at the landing site; east to the right, north up, equal scale). {} stations.",
        st.len()
    );
    let mut html = figure_block(&svg, &legend, &caption);
    if let Some(panels) = detail_panels(t)? {
        html.push_str(&panels);
    }
    html.push_str(&station_table(t));
    Ok(html)
}

/// Panels per row of the station close-ups.
const PANELS_PER_ROW: usize = 4;
/// At most this many close-ups.
const MAX_PANELS: usize = 12;
/// Side of one close-up panel, px.
const PANEL: u32 = 236;

/// Close-ups of each station at true scale, in millimetres about the truth (or the estimate
/// without truth), all at one scale: the estimate with its 2σ ellipse, the truth, the second
/// estimate and, when it falls inside, the telemetry. `None` when no station has a truth or a
/// covariance (nothing to zoom on).
fn detail_panels(t: &TraverseMap) -> Result<Option<String>, ReportError> {
    let st: Vec<_> = t
        .stations
        .iter()
        .filter(|s| {
            finite(s.estimate)
                && (s.truth.is_some_and(finite)
                    || s.covariance.as_ref().and_then(ellipse_axes).is_some())
        })
        .take(MAX_PANELS)
        .collect();
    if st.is_empty() {
        return Ok(None);
    }
    let centre =
        |s: &crate::input::TraverseStation| s.truth.filter(|p| finite(*p)).unwrap_or(s.estimate);
    // One half-width (m) for all panels: the farthest estimate, second estimate or 2σ extent.
    let mut half: f64 = 0.005;
    for s in &st {
        let c = centre(s);
        let d = |p: [f64; 2]| (p[0] - c[0]).hypot(p[1] - c[1]);
        let mut r = d(s.estimate);
        if let Some(a) = s.covariance.as_ref().and_then(ellipse_axes) {
            r = r.max(d(s.estimate) + 2.0 * a.0);
        }
        if let Some(p) = s.second.filter(|p| finite(*p)) {
            r = r.max(d(p));
        }
        half = half.max(r);
    }
    let half_mm = nice_ceil(1.15 * half * 1000.0);
    let cols = st.len().min(PANELS_PER_ROW);
    let rows = st.len().div_ceil(PANELS_PER_ROW);
    let (pw, ph) = (PANEL, PANEL - 10);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (pw * cols as u32, ph * rows as u32))
            .into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let areas = root.split_evenly((rows, cols));
        for (s, area) in st.iter().zip(areas.iter()) {
            let c = centre(s);
            let mm = |p: [f64; 2]| ((p[1] - c[1]) * 1000.0, (p[0] - c[0]) * 1000.0);
            let mut chart = ChartBuilder::on(area)
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(40)
                .build_cartesian_2d(-half_mm..half_mm, -half_mm..half_mm)
                .map_err(plot_err)?;
            let span = 2.0 * half_mm;
            let fmt = move |v: &f64| figure::tick_label(*v, span);
            chart
                .configure_mesh()
                .x_labels(5)
                .y_labels(5)
                .x_label_formatter(&fmt)
                .y_label_formatter(&fmt)
                .label_style((figure::FONT, 13).into_font().color(&figure::AXIS_TEXT))
                .axis_style(RGBColor(156, 163, 175))
                .bold_line_style(figure::GRID)
                .light_line_style(figure::GRID_FINE)
                .draw()
                .map_err(plot_err)?;
            if let Some(a) = s.covariance.as_ref().and_then(ellipse_axes) {
                let pts: Vec<(f64, f64)> = ellipse_points(s.estimate, a, 2.0, 72)
                    .into_iter()
                    .map(|(e, n)| ((e - c[1]) * 1000.0, (n - c[0]) * 1000.0))
                    .collect();
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        pts.clone(),
                        BLUE.mix(0.14).filled(),
                    )))
                    .map_err(plot_err)?;
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        pts,
                        BLUE.mix(0.8).stroke_width(1),
                    )))
                    .map_err(plot_err)?;
            }
            let inside = |p: (f64, f64)| p.0.abs() <= half_mm && p.1.abs() <= half_mm;
            if let Some(p) = s
                .telemetry
                .filter(|p| finite(*p))
                .map(mm)
                .filter(|p| inside(*p))
            {
                chart
                    .draw_series(std::iter::once(
                        EmptyElement::at(p) + Rectangle::new([(-3, -3), (3, 3)], ORANGE.filled()),
                    ))
                    .map_err(plot_err)?;
            }
            if let Some(p) = s.truth.filter(|p| finite(*p)).map(mm) {
                chart
                    .draw_series(std::iter::once(Circle::new(p, 6, INK.stroke_width(2))))
                    .map_err(plot_err)?;
            }
            if let Some(p) = s
                .second
                .filter(|p| finite(*p))
                .map(mm)
                .filter(|p| inside(*p))
            {
                chart
                    .draw_series(std::iter::once(Cross::new(p, 5, PURPLE.stroke_width(2))))
                    .map_err(plot_err)?;
            }
            chart
                .draw_series(std::iter::once(Circle::new(
                    mm(s.estimate),
                    4,
                    BLUE.filled(),
                )))
                .map_err(plot_err)?;
            let font = (figure::FONT, 16)
                .into_font()
                .style(FontStyle::Bold)
                .color(&INK);
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("station {}", s.name),
                    (-0.93 * half_mm, 0.93 * half_mm),
                    font,
                )))
                .map_err(plot_err)?;
        }
        root.present().map_err(plot_err)?;
    }
    let svg = figure::label_svg(&svg, "Station close-ups at true scale, millimetres");
    let about = if st.iter().any(|s| s.truth.is_some()) {
        "the truth"
    } else {
        "the estimate"
    };
    let mut caption = format!(
        "Close-up of each station at true scale: east and north offsets in mm about {about}, ±{} mm in every panel.",
        num(Some(half_mm), 0)
    );
    if t.stations.len() > st.len() {
        caption.push_str(&format!(" First {} stations shown.", st.len()));
    }
    Ok(Some(figure_block(&svg, &Legend::default(), &caption)))
}

/// The smallest 1/2/2.5/5 × 10ⁿ value ≥ `v` (v > 0).
fn nice_ceil(v: f64) -> f64 {
    let p = 10f64.powf(v.log10().floor());
    [1.0, 2.0, 2.5, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|x| *x >= v)
        .unwrap_or(10.0 * p)
}

fn raw_points(b: &Bounds) -> [(f64, f64); 2] {
    [(b.h.0, b.v.0), (b.h.1, b.v.1)]
}

fn dist_mm(a: [f64; 2], b: [f64; 2]) -> Option<f64> {
    Some(((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt() * 1000.0)
}

fn station_table(t: &TraverseMap) -> String {
    let st = &t.stations;
    let has_cov = st.iter().any(|s| s.covariance.is_some());
    let has_truth = st.iter().any(|s| s.truth.is_some());
    let has_tele = st.iter().any(|s| s.telemetry.is_some());
    let has_second = st.iter().any(|s| s.second.is_some());
    let mut h = String::from(
        "<thead><tr><th>Station</th><th class=\"n\">North x (m)</th><th class=\"n\">East y (m)</th>",
    );
    if has_cov {
        h.push_str("<th class=\"n\">2σ major (mm)</th><th class=\"n\">2σ minor (mm)</th>");
    }
    if has_truth {
        h.push_str("<th class=\"n\">Error to truth (mm)</th>");
        if has_tele {
            h.push_str("<th class=\"n\">Telemetry error (mm)</th>");
        }
        if has_second {
            h.push_str(&format!(
                "<th class=\"n\">{} error (mm)</th>",
                esc(t.second_label.as_deref().unwrap_or("second estimate"))
            ));
        }
    } else if has_tele {
        h.push_str("<th class=\"n\">Estimate − telemetry (mm)</th>");
    }
    h.push_str("</tr></thead><tbody>");
    for s in st {
        h.push_str(&format!(
            "<tr><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td>",
            esc(&s.name),
            num(Some(s.estimate[0]), 3),
            num(Some(s.estimate[1]), 3)
        ));
        if has_cov {
            let a = s.covariance.as_ref().and_then(ellipse_axes);
            h.push_str(&format!(
                "<td class=\"n\">{}</td><td class=\"n\">{}</td>",
                num(a.map(|a| 2000.0 * a.0), 1),
                num(a.map(|a| 2000.0 * a.1), 1)
            ));
        }
        if has_truth {
            h.push_str(&format!(
                "<td class=\"n\">{}</td>",
                num(s.truth.and_then(|t| dist_mm(s.estimate, t)), 1)
            ));
            if has_tele {
                let v = s.truth.zip(s.telemetry).and_then(|(t, m)| dist_mm(m, t));
                h.push_str(&format!("<td class=\"n\">{}</td>", num(v, 1)));
            }
            if has_second {
                let v = s.truth.zip(s.second).and_then(|(t, m)| dist_mm(m, t));
                h.push_str(&format!("<td class=\"n\">{}</td>", num(v, 1)));
            }
        } else if has_tele {
            h.push_str(&format!(
                "<td class=\"n\">{}</td>",
                num(s.telemetry.and_then(|m| dist_mm(s.estimate, m)), 1)
            ));
        }
        h.push_str("</tr>");
    }
    h.push_str("</tbody>");
    table_wrap(&h, None)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipse_of_a_diagonal_covariance() {
        let (a, b, th) = ellipse_axes(&Cov2 {
            xx: 4.0,
            xy: 0.0,
            yy: 1.0,
        })
        .unwrap();
        assert!((a - 2.0).abs() < 1e-12 && (b - 1.0).abs() < 1e-12 && th.abs() < 1e-12);
        // Major axis east: θ = 90°.
        let (a, _, th) = ellipse_axes(&Cov2 {
            xx: 1.0,
            xy: 0.0,
            yy: 9.0,
        })
        .unwrap();
        assert!((a - 3.0).abs() < 1e-12 && (th.abs() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!(
            ellipse_axes(&Cov2 {
                xx: 1.0,
                xy: 2.0,
                yy: 1.0
            })
            .is_none()
        );
        assert!(
            ellipse_axes(&Cov2 {
                xx: f64::NAN,
                xy: 0.0,
                yy: 1.0
            })
            .is_none()
        );
    }

    #[test]
    fn ellipse_points_lie_on_the_mahalanobis_contour() {
        let c = Cov2 {
            xx: 0.04,
            xy: 0.015,
            yy: 0.01,
        };
        let ax = ellipse_axes(&c).unwrap();
        let det = c.xx * c.yy - c.xy * c.xy;
        for (e, n) in ellipse_points([10.0, -3.0], ax, 2.0, 40) {
            let (dx, dy) = (n - 10.0, e + 3.0);
            // (dx, dy) C⁻¹ (dx, dy)ᵀ
            let m = (c.yy * dx * dx - 2.0 * c.xy * dx * dy + c.xx * dy * dy) / det;
            assert!((m - 4.0).abs() < 1e-9, "{m}");
        }
    }

    #[test]
    fn nice_ceilings() {
        assert_eq!(nice_ceil(0.7), 1.0);
        assert_eq!(nice_ceil(1.0), 1.0);
        assert_eq!(nice_ceil(130.0), 200.0);
        assert_eq!(nice_ceil(23.0), 25.0);
    }

    #[test]
    fn exaggeration_is_one_unless_ellipses_are_tiny() {
        assert_eq!(exaggeration(None, 1.0, 50.0), 1.0);
        assert_eq!(exaggeration(Some(3.0), 0.001, 50.0), 3.0);
        let f = exaggeration(None, 0.02, 40.0); // target 0.06·40/0.02 = 120 → 100
        assert_eq!(f, 100.0);
    }
}
