//! Predicted against true attitude: a scatter of predicted pitch and roll against their true
//! values with the one-to-one line (only where truth is given), and a table with the errors
//! and their RMS.
//!
//! Error = predicted − true, degrees; the RMS is over the rows where both are finite.

use plotters::prelude::*;

use crate::ReportError;
use crate::figure::{self, BLUE, Bounds, ORANGE, plot_err};
use crate::html::{Legend, figure_block, table_wrap};
use crate::input::AttitudeComparison;
use crate::text::{esc, num};

fn diff(p: Option<f64>, t: Option<f64>) -> Option<f64> {
    match (p, t) {
        (Some(p), Some(t)) if p.is_finite() && t.is_finite() => Some(p - t),
        _ => None,
    }
}

/// RMS of the finite values; `None` without any.
pub fn rms(values: impl IntoIterator<Item = Option<f64>>) -> Option<f64> {
    let (mut s, mut n) = (0.0, 0usize);
    for v in values.into_iter().flatten().filter(|v| v.is_finite()) {
        s += v * v;
        n += 1;
    }
    (n > 0).then(|| (s / n as f64).sqrt())
}

/// The attitude section body.
pub fn section(a: &AttitudeComparison) -> Result<String, ReportError> {
    let pairs =
        |f: fn(&crate::input::AttitudeRow) -> (Option<f64>, Option<f64>)| -> Vec<(f64, f64)> {
            a.rows
                .iter()
                .map(f)
                .filter_map(|(p, t)| match (p, t) {
                    (Some(p), Some(t)) if p.is_finite() && t.is_finite() => Some((t, p)),
                    _ => None,
                })
                .collect()
        };
    let pitch = pairs(|r| (r.predicted_pitch_deg, r.true_pitch_deg));
    let roll = pairs(|r| (r.predicted_roll_deg, r.true_roll_deg));
    let has_truth = a
        .rows
        .iter()
        .any(|r| r.true_pitch_deg.is_some() || r.true_roll_deg.is_some());
    let mut out = String::new();
    if !pitch.is_empty() || !roll.is_empty() {
        let raw = Bounds::of(
            pitch
                .iter()
                .chain(&roll)
                .flat_map(|(t, p)| [(*t, *p), (*p, *t)]),
        )
        .unwrap();
        let lo = raw.h.0.min(raw.v.0);
        let hi = raw.h.1.max(raw.v.1);
        let pad = (0.08 * (hi - lo)).max(0.5);
        let (lo, hi) = (lo - pad, hi + pad);
        let side = 380;
        let (w, h) = figure::chart_size(side, side);
        let b = Bounds {
            h: (lo, hi),
            v: (lo, hi),
        };
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
            root.fill(&WHITE).map_err(plot_err)?;
            let mut chart = ChartBuilder::on(&root)
                .margin(figure::MARGIN)
                .x_label_area_size(figure::X_LABEL_AREA)
                .y_label_area_size(figure::Y_LABEL_AREA)
                .build_cartesian_2d(lo..hi, lo..hi)
                .map_err(plot_err)?;
            figure::style_mesh(&mut chart, "True (°)", "Predicted (°)", b, true)?;
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(lo, lo), (hi, hi)],
                    5,
                    4,
                    RGBColor(156, 163, 175).stroke_width(1),
                ))
                .map_err(plot_err)?;
            chart
                .draw_series(
                    pitch
                        .iter()
                        .map(|p| Circle::new(*p, 5, BLUE.mix(0.85).filled())),
                )
                .map_err(plot_err)?;
            chart
                .draw_series(
                    roll.iter()
                        .map(|p| TriangleMarker::new(*p, 6, ORANGE.mix(0.9).filled())),
                )
                .map_err(plot_err)?;
            root.present().map_err(plot_err)?;
        }
        let svg = figure::label_svg(&svg, "Predicted against true pitch and roll");
        let mut legend = Legend::default();
        legend.marker("pitch", BLUE, "dot");
        legend.marker("roll", ORANGE, "triangle");
        legend.line("one-to-one", RGBColor(156, 163, 175), true);
        out.push_str(&figure_block(
            &svg,
            &legend,
            "Predicted attitude against truth; points on the dashed line are exact.",
        ));
    }
    let mut h = String::from("<thead><tr><th>Pose</th><th class=\"n sep\">Pitch pred. (°)</th>");
    if has_truth {
        h.push_str("<th class=\"n\">Pitch true (°)</th><th class=\"n\">Error (°)</th>");
    }
    h.push_str("<th class=\"n sep\">Roll pred. (°)</th>");
    if has_truth {
        h.push_str("<th class=\"n\">Roll true (°)</th><th class=\"n\">Error (°)</th>");
    }
    h.push_str("</tr></thead><tbody>");
    for r in &a.rows {
        h.push_str(&format!(
            "<tr><td>{}</td><td class=\"n sep\">{}</td>",
            esc(&r.label),
            num(r.predicted_pitch_deg, 2)
        ));
        if has_truth {
            h.push_str(&format!(
                "<td class=\"n\">{}</td><td class=\"n\">{}</td>",
                num(r.true_pitch_deg, 2),
                num(diff(r.predicted_pitch_deg, r.true_pitch_deg), 2)
            ));
        }
        h.push_str(&format!(
            "<td class=\"n sep\">{}</td>",
            num(r.predicted_roll_deg, 2)
        ));
        if has_truth {
            h.push_str(&format!(
                "<td class=\"n\">{}</td><td class=\"n\">{}</td>",
                num(r.true_roll_deg, 2),
                num(diff(r.predicted_roll_deg, r.true_roll_deg), 2)
            ));
        }
        h.push_str("</tr>");
    }
    if has_truth && !a.rows.is_empty() {
        let rp = rms(a
            .rows
            .iter()
            .map(|r| diff(r.predicted_pitch_deg, r.true_pitch_deg)));
        let rr = rms(a
            .rows
            .iter()
            .map(|r| diff(r.predicted_roll_deg, r.true_roll_deg)));
        h.push_str(&format!(
            "<tr class=\"mean\"><td>RMS error</td><td class=\"n sep\"></td><td class=\"n\"></td><td class=\"n\">{}</td><td class=\"n sep\"></td><td class=\"n\"></td><td class=\"n\">{}</td></tr>",
            num(rp, 2),
            num(rr, 2)
        ));
    }
    h.push_str("</tbody>");
    let table = table_wrap(&h, a.caption.as_deref());
    if out.is_empty() {
        Ok(table)
    } else {
        Ok(format!(
            "<div class=\"two\"><div>{out}</div><div>{table}</div></div>"
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rms_skips_missing() {
        assert_eq!(
            rms([Some(3.0), None, Some(-4.0), Some(f64::NAN)]),
            Some((12.5f64).sqrt())
        );
        assert_eq!(rms([None]), None);
    }
}
