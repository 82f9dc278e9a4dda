//! Page assembly: the document shell (inline CSS, a Content-Security-Policy that forbids
//! scripts and every network fetch), the header with the key-number cards, the table of
//! contents, section frames, figure blocks with HTML legends, and the footer.
//!
//! The page is also well-formed XML (void elements self-closed, no named entities beyond
//! XML's five), so tests can parse it whole.

use plotters::style::RGBColor;

use crate::figure::css;
use crate::input::{KeyNumber, ReportInput};
use crate::text::{auto_decimals, esc, num};

/// The stylesheet, inlined into `<style>`.
pub const CSS: &str = include_str!("style.css");

/// A legend under a figure: swatch + label per entry.
#[derive(Debug, Default)]
pub struct Legend {
    entries: Vec<(String, String, &'static str)>,
}

impl Legend {
    /// A line swatch (dashed or solid).
    pub fn line(&mut self, label: &str, color: RGBColor, dashed: bool) {
        self.entries.push((
            label.to_string(),
            css(color),
            if dashed { "dashed" } else { "line" },
        ));
    }

    /// A marker swatch: "dot", "ring", "cross", "ellipse", "area", "arrow", "triangle".
    pub fn marker(&mut self, label: &str, color: RGBColor, kind: &'static str) {
        self.entries.push((label.to_string(), css(color), kind));
    }

    fn swatch(color: &str, kind: &str) -> String {
        let body = match kind {
            "dashed" => format!(
                "<line x1=\"1\" y1=\"7\" x2=\"21\" y2=\"7\" stroke=\"{color}\" stroke-width=\"2.5\" stroke-dasharray=\"5 3\"/>"
            ),
            "line" => format!(
                "<line x1=\"1\" y1=\"7\" x2=\"21\" y2=\"7\" stroke=\"{color}\" stroke-width=\"2.5\"/>"
            ),
            "dot" => format!(
                "<line x1=\"1\" y1=\"7\" x2=\"21\" y2=\"7\" stroke=\"{color}\" stroke-width=\"2\"/><circle cx=\"11\" cy=\"7\" r=\"4\" fill=\"{color}\"/>"
            ),
            "ring" => format!(
                "<circle cx=\"11\" cy=\"7\" r=\"5\" fill=\"none\" stroke=\"{color}\" stroke-width=\"2\"/>"
            ),
            "cross" => {
                format!("<path d=\"M7 3L15 11M15 3L7 11\" stroke=\"{color}\" stroke-width=\"2\"/>")
            }
            "ellipse" => format!(
                "<ellipse cx=\"11\" cy=\"7\" rx=\"9\" ry=\"5\" fill=\"{color}\" fill-opacity=\"0.15\" stroke=\"{color}\"/>"
            ),
            "area" => format!(
                "<rect x=\"2\" y=\"2\" width=\"18\" height=\"10\" rx=\"2\" fill=\"{color}\" fill-opacity=\"0.45\"/>"
            ),
            "arrow" => format!(
                "<circle cx=\"6\" cy=\"7\" r=\"4.5\" fill=\"{color}\" stroke=\"#fff\"/><path d=\"M10 7H20M16 4L20 7L16 10\" fill=\"none\" stroke=\"{color}\" stroke-width=\"2\"/>"
            ),
            _ => format!("<path d=\"M11 1L18 13H4Z\" fill=\"{color}\" stroke=\"#fff\"/>"),
        };
        format!(
            "<svg class=\"sw\" width=\"22\" height=\"14\" viewBox=\"0 0 22 14\" xmlns=\"http://www.w3.org/2000/svg\" aria-hidden=\"true\">{body}</svg>"
        )
    }

    /// The legend as HTML.
    pub fn html(&self) -> String {
        if self.entries.is_empty() {
            return String::new();
        }
        let mut h = String::from("<div class=\"legend\">");
        for (label, color, kind) in &self.entries {
            h.push_str(&format!(
                "<span>{}{}</span>",
                Self::swatch(color, kind),
                esc(label)
            ));
        }
        h.push_str("</div>");
        h
    }
}

/// A `<figure>` with an inline SVG, its legend and a caption (escaped here).
pub fn figure_block(svg: &str, legend: &Legend, caption: &str) -> String {
    format!(
        "<figure>{svg}{}<figcaption>{}</figcaption></figure>",
        legend.html(),
        esc(caption)
    )
}

/// A table (the `thead`/`tbody` markup given) in a scrolling wrapper, with a caption under it.
pub fn table_wrap(inner: &str, caption: Option<&str>) -> String {
    let cap = caption
        .map(|c| format!("<p class=\"note\">{}</p>", esc(c)))
        .unwrap_or_default();
    format!("<div class=\"tablewrap\"><table>{inner}</table></div>{cap}")
}

/// A section of the page: anchor id, heading, a lead sentence, the body.
pub fn section(id: &str, title: &str, lead: &str, body: &str) -> String {
    let lead = if lead.is_empty() {
        String::new()
    } else {
        format!("<p class=\"lead\">{}</p>", esc(lead))
    };
    format!(
        "<section id=\"{id}\"><h2>{}</h2>{lead}{body}</section>\n",
        esc(title)
    )
}

fn card(k: &KeyNumber) -> String {
    let d = k
        .decimals
        .unwrap_or_else(|| k.value.map_or(0, auto_decimals));
    let value = num(k.value, d);
    let unit = match (&k.unit, k.value.is_some_and(f64::is_finite)) {
        (Some(u), true) if !u.is_empty() => format!("<span class=\"unit\">{}</span>", esc(u)),
        _ => String::new(),
    };
    let detail = k
        .detail
        .as_ref()
        .map(|d| format!("<div class=\"detail\">{}</div>", esc(d)))
        .unwrap_or_default();
    format!(
        "<div class=\"card\"><div class=\"label\">{}</div><div class=\"value\">{value}{unit}</div>{detail}</div>",
        esc(&k.label)
    )
}

/// The whole document around the rendered sections (`(id, title, html)` in page order).
pub fn page(input: &ReportInput, sections: &[(&str, &str, String)]) -> String {
    let mut h =
        String::with_capacity(64 * 1024 + sections.iter().map(|s| s.2.len()).sum::<usize>());
    h.push_str("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\"/>\n");
    h.push_str("<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; img-src data:; style-src 'unsafe-inline'\"/>\n");
    h.push_str("<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"/>\n");
    if let Some(g) = &input.generator {
        h.push_str(&format!(
            "<meta name=\"generator\" content=\"{}\"/>\n",
            esc(g)
        ));
    }
    h.push_str(&format!(
        "<title>{}</title>\n<style>\n{CSS}</style>\n</head>\n<body>\n",
        esc(&input.title)
    ));

    let has_cards = !input.key_numbers.is_empty();
    h.push_str(&format!(
        "<header class=\"top{}\"><div class=\"wrap\"><div class=\"kicker\">roverloc run report</div><h1>{}</h1>",
        if has_cards { " with-cards" } else { "" },
        esc(&input.title)
    ));
    if let Some(s) = &input.subtitle {
        h.push_str(&format!("<p class=\"sub\">{}</p>", esc(s)));
    }
    let meta: Vec<String> = [input.generator.as_ref(), input.date.as_ref()]
        .into_iter()
        .flatten()
        .map(|s| esc(s))
        .collect();
    if !meta.is_empty() {
        h.push_str(&format!("<p class=\"meta\">{}</p>", meta.join(" · ")));
    }
    h.push_str("</div></header>\n<main class=\"wrap\">\n");
    if has_cards {
        h.push_str("<div class=\"cards\" id=\"key-numbers\">");
        for k in &input.key_numbers {
            h.push_str(&card(k));
        }
        h.push_str("</div>\n");
    }
    if sections.len() > 1 {
        h.push_str("<nav class=\"toc\">");
        for (id, title, _) in sections {
            h.push_str(&format!("<a href=\"#{id}\">{}</a>", esc(title)));
        }
        h.push_str("</nav>\n");
    }
    for (_, _, body) in sections {
        h.push_str(body);
    }
    h.push_str("</main>\n<footer class=\"wrap\">");
    let mut foot = vec![esc(input.generator.as_deref().unwrap_or("roverloc"))];
    if let Some(d) = &input.date {
        foot.push(esc(d));
    }
    foot.push("self-contained report: no scripts, no network".to_string());
    h.push_str(&foot.join(" · "));
    h.push_str("</footer>\n</body>\n</html>\n");
    h
}
