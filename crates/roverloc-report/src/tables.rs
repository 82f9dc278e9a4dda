//! The tables: Table I (camera pose errors by station and method, with a means row and the
//! smallest δ of each row marked), Table IV (terrain error by method and range band), the
//! data-driven site table, stage timings with bars, warnings and the run configuration.
//!
//! # Failure modes
//! A Table I row whose cell count differs from the method count, or a data-table row whose
//! length differs from the column count, is a [`ReportError::Table`].

use crate::ReportError;
use crate::html::table_wrap;
use crate::input::{
    ConfigEntry, DataTable, PoseErrorTable, StageTiming, TableValue, TerrainErrorTable,
};
use crate::text::{esc, finite_mean, num};

/// Table I (seed 002's form).
pub fn pose_errors(t: &PoseErrorTable) -> Result<String, ReportError> {
    let m = t.methods.len();
    for (i, r) in t.rows.iter().enumerate() {
        if r.cells.len() != m {
            return Err(ReportError::Table {
                table: "camera_pose_errors",
                row: i,
                expected: m,
                got: r.cells.len(),
            });
        }
    }
    let mut h = String::from("<thead><tr class=\"group\"><th></th>");
    for name in &t.methods {
        h.push_str(&format!(
            "<th colspan=\"3\" class=\"sep\">{}</th>",
            esc(name)
        ));
    }
    h.push_str("</tr><tr><th>Station</th>");
    for _ in &t.methods {
        h.push_str("<th class=\"n sep\">δ (mm)</th><th class=\"n\">angle (°)</th><th class=\"n\">σ0 (px)</th>");
    }
    h.push_str("</tr></thead><tbody>");
    let best = |cells: &[Option<f64>]| -> Option<usize> {
        let mut b: Option<(usize, f64)> = None;
        for (i, v) in cells.iter().enumerate() {
            if let Some(v) = v.filter(|v| v.is_finite())
                && b.is_none_or(|(_, bv)| v < bv)
            {
                b = Some((i, v));
            }
        }
        b.filter(|_| {
            cells
                .iter()
                .filter(|v| v.is_some_and(f64::is_finite))
                .count()
                > 1
        })
        .map(|(i, _)| i)
    };
    let row =
        |label: &str, cells: &[(Option<f64>, Option<f64>, Option<f64>)], class: &str| -> String {
            let d: Vec<Option<f64>> = cells.iter().map(|c| c.0).collect();
            let b = best(&d);
            let mut s = format!("<tr{class}><td>{}</td>", esc(label));
            for (i, c) in cells.iter().enumerate() {
                let mark = if b == Some(i) { " best" } else { "" };
                s.push_str(&format!(
                "<td class=\"n sep{mark}\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td>",
                num(c.0, 2),
                num(c.1, 3),
                num(c.2, 2)
            ));
            }
            s.push_str("</tr>");
            s
        };
    for r in &t.rows {
        let cells: Vec<_> = r
            .cells
            .iter()
            .map(|c| (c.position_mm, c.angle_deg, c.sigma0))
            .collect();
        h.push_str(&row(&r.station, &cells, ""));
    }
    if !t.rows.is_empty() {
        let means: Vec<_> = (0..m)
            .map(|j| {
                (
                    finite_mean(t.rows.iter().map(|r| r.cells[j].position_mm)),
                    finite_mean(t.rows.iter().map(|r| r.cells[j].angle_deg)),
                    finite_mean(t.rows.iter().map(|r| r.cells[j].sigma0)),
                )
            })
            .collect();
        h.push_str(&row("mean", &means, " class=\"mean\""));
    }
    h.push_str("</tbody>");
    Ok(table_wrap(&h, t.caption.as_deref()))
}

/// Table IV: rows of one method are grouped under its name.
pub fn terrain_errors(t: &TerrainErrorTable) -> String {
    let mut h = String::from(
        "<thead><tr><th>Method</th><th>Range band</th><th class=\"n\">MAE (mm)</th><th class=\"n\">RMS (mm)</th><th class=\"n\">Cells</th><th class=\"n\">σ-consistency</th></tr></thead><tbody>",
    );
    let mut i = 0;
    while i < t.rows.len() {
        let method = &t.rows[i].method;
        let n = t.rows[i..]
            .iter()
            .take_while(|r| &r.method == method)
            .count();
        for (k, r) in t.rows[i..i + n].iter().enumerate() {
            h.push_str("<tr>");
            if k == 0 {
                h.push_str(&format!(
                    "<td rowspan=\"{n}\"><strong>{}</strong></td>",
                    esc(method)
                ));
            }
            h.push_str(&format!(
                "<td>{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td></tr>",
                esc(&r.band),
                num(r.mae_mm, 1),
                num(r.rms_mm, 1),
                r.cells.map_or_else(|| num(None, 0), |c| c.to_string()),
                num(r.sigma_consistency, 2)
            ));
        }
        i += n;
    }
    h.push_str("</tbody>");
    table_wrap(&h, t.caption.as_deref())
}

/// A table whose columns are data.
pub fn data_table(t: &DataTable, name: &'static str) -> Result<String, ReportError> {
    for (i, r) in t.rows.iter().enumerate() {
        if r.len() != t.columns.len() {
            return Err(ReportError::Table {
                table: name,
                row: i,
                expected: t.columns.len(),
                got: r.len(),
            });
        }
    }
    let numeric: Vec<bool> = (0..t.columns.len())
        .map(|j| t.rows.iter().all(|r| !matches!(r[j], TableValue::Text(_))))
        .collect();
    let mut h = String::from("<thead><tr>");
    for (c, n) in t.columns.iter().zip(&numeric) {
        let unit = c
            .unit
            .as_ref()
            .map(|u| format!(" ({})", esc(u)))
            .unwrap_or_default();
        h.push_str(&format!(
            "<th{}>{}{unit}</th>",
            if *n { " class=\"n\"" } else { "" },
            esc(&c.name)
        ));
    }
    h.push_str("</tr></thead><tbody>");
    for r in &t.rows {
        h.push_str("<tr>");
        for ((v, c), n) in r.iter().zip(&t.columns).zip(&numeric) {
            let cls = if *n { " class=\"n\"" } else { "" };
            let text = match v {
                TableValue::Number(x) => num(Some(*x), c.decimals.unwrap_or(2)),
                TableValue::Text(s) => esc(s),
                TableValue::Empty => num(None, 0),
            };
            h.push_str(&format!("<td{cls}>{text}</td>"));
        }
        h.push_str("</tr>");
    }
    h.push_str("</tbody>");
    Ok(table_wrap(&h, t.caption.as_deref()))
}

/// Stage timings with a bar scaled to the longest stage.
pub fn timings(stages: &[StageTiming]) -> String {
    let max = stages
        .iter()
        .filter_map(|s| s.seconds.filter(|v| v.is_finite() && *v > 0.0))
        .fold(0.0, f64::max);
    let mut h = String::from(
        "<thead><tr><th>Stage</th><th class=\"n\">Wall time (s)</th><th></th></tr></thead><tbody>",
    );
    for s in stages {
        let pct = match s.seconds {
            Some(v) if v.is_finite() && v > 0.0 && max > 0.0 => 100.0 * v / max,
            _ => 0.0,
        };
        h.push_str(&format!(
            "<tr><td>{}</td><td class=\"n\">{}</td><td style=\"width:55%\"><div class=\"bar\"><span style=\"width:{:.1}%\"></span></div></td></tr>",
            esc(&s.stage),
            num(s.seconds, if s.seconds.is_some_and(|v| v.abs() < 10.0) { 2 } else { 1 }),
            pct
        ));
    }
    h.push_str("</tbody>");
    table_wrap(&h, None)
}

/// The warnings list.
pub fn warnings(w: &[String]) -> String {
    let mut h = String::from("<ul class=\"warnings\">");
    for line in w {
        h.push_str(&format!("<li>{}</li>", esc(line)));
    }
    h.push_str("</ul>");
    h
}

/// The run configuration as a key/value table.
pub fn config(entries: &[ConfigEntry]) -> String {
    let mut h = String::from("<thead><tr><th>Key</th><th>Value</th></tr></thead><tbody>");
    for e in entries {
        h.push_str(&format!(
            "<tr><td class=\"key\">{}</td><td class=\"val\">{}</td></tr>",
            esc(&e.key),
            esc(&e.value)
        ));
    }
    h.push_str("</tbody>");
    table_wrap(&h, None)
}
