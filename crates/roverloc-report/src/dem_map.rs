//! The DEM figure: the hillshade as an embedded PNG under an SVG chart in metres (north up,
//! east right, equal scale), the feasible cells as a second, translucent green PNG, and the
//! vector overlays on top: planned paths, ranked sites with heading arrows and rank labels,
//! the rover's pose.
//!
//! # Method
//! plotters draws the axes and overlays; the rasters go in as SVG `<image>` elements with
//! `data:` URIs at the plotting area, which spans the raster's outer cell edges exactly, so a
//! cell centre `(x, y)` of [`DemMap`]'s georeference lands at its chart coordinate. (A
//! placeholder rectangle drawn before the overlays is replaced by the images, which keeps
//! them under the vectors.) Rasters over [`MAX_SIDE`] px on a side are box-filtered by an
//! integer factor first, so a report stays small.
//!
//! # Failure modes
//! [`ReportError::BadRaster`] for a size mismatch, an unsupported channel count or a bad
//! georeference.

use plotters::prelude::*;

use crate::ReportError;
use crate::figure::{self, Bounds, INK, PATH_COLORS, ROVER, SITE, centered, plot_err};
use crate::html::{Legend, figure_block};
use crate::input::DemMap;
use crate::png::{data_uri, encode_png, reduce, reduction_factor};

/// The largest raster side embedded without reduction, px.
pub const MAX_SIDE: usize = 800;
/// The colour of the placeholder rectangle that becomes the raster images.
const PLACEHOLDER: RGBColor = RGBColor(1, 2, 3);

/// Checks the raster and georeference.
pub fn validate(d: &DemMap) -> Result<(), ReportError> {
    let r = &d.hillshade;
    if r.rows == 0 || r.cols == 0 {
        return Err(ReportError::BadRaster(format!(
            "hillshade is {} × {} (empty)",
            r.rows, r.cols
        )));
    }
    if r.channels != 1 && r.channels != 3 {
        return Err(ReportError::BadRaster(format!(
            "hillshade has {} channels (1 or 3 needed)",
            r.channels
        )));
    }
    let n = r.rows * r.cols * usize::from(r.channels);
    if r.pixels.len() != n {
        return Err(ReportError::BadRaster(format!(
            "hillshade has {} bytes, {} × {} × {} = {n} needed",
            r.pixels.len(),
            r.rows,
            r.cols,
            r.channels
        )));
    }
    if !(d.cell_m.is_finite()
        && d.cell_m > 0.0
        && d.origin[0].is_finite()
        && d.origin[1].is_finite())
    {
        return Err(ReportError::BadRaster(
            "DEM georeference: origin must be finite and cell_m finite and positive".into(),
        ));
    }
    if let Some(m) = &d.feasible
        && m.len() != r.rows * r.cols
    {
        return Err(ReportError::BadRaster(format!(
            "feasible mask has {} cells, {} × {} needed",
            m.len(),
            r.rows,
            r.cols
        )));
    }
    Ok(())
}

/// Chart bounds of the raster's outer cell edges `(east, north)`.
pub fn raster_bounds(d: &DemMap) -> Bounds {
    let (rows, cols, c) = (d.hillshade.rows as f64, d.hillshade.cols as f64, d.cell_m);
    Bounds {
        h: (d.origin[1] - 0.5 * c, d.origin[1] + (cols - 0.5) * c),
        v: (d.origin[0] - (rows - 0.5) * c, d.origin[0] + 0.5 * c),
    }
}

fn en(p: [f64; 2]) -> (f64, f64) {
    (p[1], p[0])
}

/// Unit heading vector `(east, north)` of a yaw in degrees clockwise from north.
pub fn heading(yaw_deg: f64) -> (f64, f64) {
    let (s, c) = yaw_deg.to_radians().sin_cos();
    (s, c)
}

/// The DEM figure (`<figure>` with legend and caption).
pub fn figure(d: &DemMap) -> Result<String, ReportError> {
    validate(d)?;
    let r = &d.hillshade;
    let f = reduction_factor(r.rows, r.cols, MAX_SIDE);
    let ch = usize::from(r.channels);
    let (px, rr, rc) = reduce(&r.pixels, r.rows, r.cols, ch, f);
    let shade_uri = data_uri(&encode_png(&px, rc, rr, r.channels)?);
    let mask_uri = match &d.feasible {
        Some(m) if m.iter().any(|v| *v) => {
            let mut rgba = vec![0u8; m.len() * 4];
            for (i, v) in m.iter().enumerate() {
                if *v {
                    rgba[4 * i..4 * i + 4].copy_from_slice(&figure::FEASIBLE_RGBA);
                }
            }
            let (mp, mr, mc) = reduce(&rgba, r.rows, r.cols, 4, f);
            Some(data_uri(&encode_png(&mp, mc, mr, 4)?))
        }
        _ => None,
    };

    let b = raster_bounds(d);
    let (e_span, n_span) = (b.h.1 - b.h.0, b.v.1 - b.v.0);
    let s = (640.0 / e_span).min(600.0 / n_span);
    let (pw, ph) = (
        (e_span * s).round().max(120.0) as u32,
        (n_span * s).round().max(120.0) as u32,
    );
    let (w, h) = figure::chart_size(pw, ph);
    let extent = b.extent();

    let mut legend = Legend::default();
    let mut svg = String::new();
    let area;
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut chart = ChartBuilder::on(&root)
            .margin(figure::MARGIN)
            .x_label_area_size(figure::X_LABEL_AREA)
            .y_label_area_size(figure::Y_LABEL_AREA)
            .build_cartesian_2d(b.h.0..b.h.1, b.v.0..b.v.1)
            .map_err(plot_err)?;
        figure::style_mesh(&mut chart, "East y (m)", "North x (m)", b, false)?;
        area = chart.plotting_area().get_pixel_range();
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(b.h.0, b.v.0), (b.h.1, b.v.1)],
                PLACEHOLDER.filled(),
            )))
            .map_err(plot_err)?;
        if mask_uri.is_some() {
            legend.marker("feasible cells", RGBColor(22, 163, 74), "area");
        }

        // Paths: a white casing under a coloured line, one colour per label.
        let mut labels: Vec<&str> = Vec::new();
        for p in &d.paths {
            let pts: Vec<(f64, f64)> = p
                .points
                .iter()
                .filter(|q| q[0].is_finite() && q[1].is_finite())
                .map(|q| en(*q))
                .collect();
            if pts.len() < 2 {
                continue;
            }
            let k = match labels.iter().position(|l| *l == p.label) {
                Some(k) => k,
                None => {
                    labels.push(&p.label);
                    legend.line(
                        &p.label,
                        PATH_COLORS[(labels.len() - 1) % PATH_COLORS.len()],
                        false,
                    );
                    labels.len() - 1
                }
            };
            let color = PATH_COLORS[k % PATH_COLORS.len()];
            chart
                .draw_series(std::iter::once(PathElement::new(
                    pts.clone(),
                    WHITE.mix(0.75).stroke_width(5),
                )))
                .map_err(plot_err)?;
            chart
                .draw_series(std::iter::once(PathElement::new(
                    pts,
                    color.stroke_width(3),
                )))
                .map_err(plot_err)?;
        }

        // Sites: heading arrow, then a numbered disc.
        let len = 0.07 * extent;
        let sites: Vec<_> = d
            .sites
            .iter()
            .filter(|s| s.position[0].is_finite() && s.position[1].is_finite())
            .collect();
        for s in &sites {
            if let Some(yaw) = s.yaw_deg.filter(|y| y.is_finite()) {
                let (ue, un) = heading(yaw);
                let p = en(s.position);
                let tip = (p.0 + len * ue, p.1 + len * un);
                let (hl, hw) = (0.3 * len, 0.16 * len);
                let base = (tip.0 - hl * ue, tip.1 - hl * un);
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![p, base],
                        SITE.stroke_width(3),
                    )))
                    .map_err(plot_err)?;
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        vec![
                            tip,
                            (base.0 + hw * un, base.1 - hw * ue),
                            (base.0 - hw * un, base.1 + hw * ue),
                        ],
                        SITE.filled(),
                    )))
                    .map_err(plot_err)?;
            }
        }
        chart
            .draw_series(sites.iter().map(|s| {
                EmptyElement::at(en(s.position))
                    + Circle::new((0, 0), 9, SITE.filled())
                    + Circle::new((0, 0), 9, WHITE.stroke_width(2))
                    + Text::new(s.rank.to_string(), (0, 0), centered(15, WHITE, true))
            }))
            .map_err(plot_err)?;
        if !sites.is_empty() {
            legend.marker("ranked site (heading)", SITE, "arrow");
        }

        if let Some(rv) = d
            .rover
            .filter(|r| r.position.iter().all(|v| v.is_finite()) && r.yaw_deg.is_finite())
        {
            let (ue, un) = heading(rv.yaw_deg);
            let p = en(rv.position);
            let l = 0.045 * extent;
            let tri = vec![
                (p.0 + l * ue, p.1 + l * un),
                (
                    p.0 - 0.6 * l * ue + 0.5 * l * un,
                    p.1 - 0.6 * l * un - 0.5 * l * ue,
                ),
                (
                    p.0 - 0.6 * l * ue - 0.5 * l * un,
                    p.1 - 0.6 * l * un + 0.5 * l * ue,
                ),
            ];
            chart
                .draw_series(std::iter::once(Polygon::new(tri.clone(), ROVER.filled())))
                .map_err(plot_err)?;
            let mut outline = tri.clone();
            outline.push(tri[0]);
            chart
                .draw_series(std::iter::once(PathElement::new(
                    outline,
                    WHITE.stroke_width(2),
                )))
                .map_err(plot_err)?;
            legend.marker("rover (heading)", ROVER, "triangle");
        }
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(b.h.0, b.v.0), (b.h.1, b.v.1)],
                INK.mix(0.35).stroke_width(1),
            )))
            .map_err(plot_err)?;
        root.present().map_err(plot_err)?;
    }
    let (x0, y0) = (area.0.start, area.1.start);
    let (iw, ih) = (area.0.end - area.0.start, area.1.end - area.1.start);
    let mut images = format!(
        "<image x=\"{x0}\" y=\"{y0}\" width=\"{iw}\" height=\"{ih}\" preserveAspectRatio=\"none\" href=\"{shade_uri}\"/>\n"
    );
    if let Some(m) = &mask_uri {
        images.push_str(&format!(
            "<image x=\"{x0}\" y=\"{y0}\" width=\"{iw}\" height=\"{ih}\" preserveAspectRatio=\"none\" style=\"image-rendering:pixelated\" href=\"{m}\"/>\n"
        ));
    }
    let svg = replace_placeholder(&svg, &images)?;
    let svg = figure::label_svg(
        &svg,
        "DEM hillshade with feasible cells, ranked sites and paths, north up",
    );
    let mut caption = format!(
        "Hillshade of the DEM, {} × {} cells of {} cm (north up, east right, equal scale).",
        r.rows,
        r.cols,
        crate::text::num(Some(d.cell_m * 100.0), 1)
    );
    if f > 1 {
        caption.push_str(&format!(" Embedded at 1/{f} resolution."));
    }
    if let Some(c) = &d.caption {
        caption.push(' ');
        caption.push_str(c);
    }
    Ok(figure_block(&svg, &legend, &caption))
}

/// Replaces the placeholder `<rect …/>` by the image elements.
fn replace_placeholder(svg: &str, images: &str) -> Result<String, ReportError> {
    let key = "fill=\"#010203\"";
    let at = svg
        .find(key)
        .ok_or_else(|| ReportError::Plot("raster placeholder not found in the SVG".into()))?;
    let start = svg[..at]
        .rfind("<rect")
        .ok_or_else(|| ReportError::Plot("raster placeholder element not found".into()))?;
    let end = at
        + svg[at..]
            .find("/>")
            .ok_or_else(|| ReportError::Plot("raster placeholder not closed".into()))?
        + 2;
    let end = if svg[end..].starts_with('\n') {
        end + 1
    } else {
        end
    };
    Ok(format!("{}{images}{}", &svg[..start], &svg[end..]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::Raster;

    fn tiny() -> DemMap {
        DemMap {
            hillshade: Raster {
                rows: 3,
                cols: 4,
                channels: 1,
                pixels: vec![128; 12],
            },
            origin: [10.0, -2.0],
            cell_m: 0.5,
            ..DemMap::default()
        }
    }

    #[test]
    fn bounds_are_the_outer_cell_edges_north_up() {
        let b = raster_bounds(&tiny());
        // Columns run east from y = −2 (cell centre): edges −2.25 … −2 + 3.5·0.5.
        assert_eq!(b.h, (-2.25, -0.25));
        // Rows run south from x = 10: edges 10 − 2.5·0.5 … 10.25.
        assert_eq!(b.v, (8.75, 10.25));
    }

    #[test]
    fn heading_is_clockwise_from_north() {
        let (e, n) = heading(90.0);
        assert!((e - 1.0).abs() < 1e-12 && n.abs() < 1e-12);
        let (e, n) = heading(0.0);
        assert!(e.abs() < 1e-12 && (n - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bad_rasters_are_errors() {
        let mut d = tiny();
        d.hillshade.pixels.pop();
        assert!(matches!(validate(&d), Err(ReportError::BadRaster(_))));
        let mut d = tiny();
        d.hillshade.channels = 2;
        assert!(validate(&d).is_err());
        let mut d = tiny();
        d.cell_m = 0.0;
        assert!(validate(&d).is_err());
        let mut d = tiny();
        d.feasible = Some(vec![true; 5]);
        assert!(validate(&d).is_err());
        assert!(validate(&tiny()).is_ok());
    }

    #[test]
    fn the_figure_embeds_both_rasters_under_the_overlays() {
        let mut d = tiny();
        d.feasible = Some(vec![
            true, false, true, false, true, false, true, false, true, false, true, false,
        ]);
        d.sites.push(crate::input::SiteMarker {
            rank: 1,
            position: [9.5, -1.0],
            yaw_deg: Some(45.0),
        });
        let html = figure(&d).unwrap();
        assert_eq!(html.matches("<image ").count(), 2);
        assert!(!html.contains("#010203"));
        let img = html.find("<image ").unwrap();
        let disc = html.find("<circle").unwrap();
        assert!(img < disc, "rasters must come before the site markers");
    }
}
