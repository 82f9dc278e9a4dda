//! The report's contract: sections render when given and vanish when absent, non-finite
//! numbers show "–", caller text cannot inject markup, output is deterministic, the document
//! and its SVGs are well-formed XML, the DEM is drawn north up where its georeference says,
//! and a large hillshade keeps the page under 1 MB.

use roverloc_report::*;

const SECTIONS: [&str; 9] = [
    "key-numbers",
    "warnings",
    "traverse",
    "camera-poses",
    "terrain",
    "terrain-accuracy",
    "attitude",
    "timings",
    "config",
];

fn render(input: &ReportInput) -> String {
    render_html(input).expect("render")
}

fn has_section(html: &str, id: &str) -> bool {
    html.contains(&format!("id=\"{id}\""))
}

/// The page with every `data:` URI payload removed (base64 may spell "NaN").
fn without_data(html: &str) -> String {
    let mut out = String::new();
    let mut rest = html;
    while let Some(i) = rest.find("data:image/png;base64,") {
        out.push_str(&rest[..i]);
        let tail = &rest[i..];
        let end = tail.find('"').unwrap_or(tail.len());
        rest = &tail[end..];
    }
    out.push_str(rest);
    out
}

fn parse(html: &str) -> roxmltree::Document<'_> {
    let opt = roxmltree::ParsingOptions {
        allow_dtd: true,
        ..Default::default()
    };
    roxmltree::Document::parse_with_options(html, opt).expect("the page is well-formed XML")
}

#[test]
fn the_example_renders_every_section_with_its_figures() {
    let html = render(&ReportInput::example());
    for id in SECTIONS {
        assert!(has_section(&html, id), "section {id} missing");
    }
    let doc = parse(&html);
    let figures = doc
        .descendants()
        .filter(|n| n.has_tag_name("svg") && n.attribute("role") == Some("img"))
        .count();
    assert_eq!(
        figures, 4,
        "traverse map and close-ups, DEM and attitude figures"
    );
    let images = doc
        .descendants()
        .filter(|n| n.has_tag_name("image"))
        .count();
    assert_eq!(images, 2, "hillshade and feasible mask");
    assert!(
        html.contains("Umeyama baseline")
            && html.contains("classical_tr")
            && html.contains("kriging")
    );
    assert!(
        html.contains("2σ ellipse, drawn ×"),
        "tiny ellipses are exaggerated and say so"
    );
    assert!(!html.contains("<script"), "no scripts");
    assert!(html.contains("Content-Security-Policy"));
    // No network: nothing but data: URIs is referenced.
    for attr in ["src=\"http", "href=\"http", "url(", "@import"] {
        assert!(!html.contains(attr), "external reference {attr}");
    }
}

#[test]
fn a_title_alone_renders_and_every_absent_section_is_omitted() {
    let html = render(&ReportInput::new("only a title"));
    assert!(html.contains("<h1>only a title</h1>"));
    assert!(!html.contains("<section"));
    assert!(!html.contains("<svg"));
    for id in SECTIONS {
        assert!(!has_section(&html, id), "{id} should be absent");
    }
    parse(&html);
}

#[test]
fn each_section_renders_alone() {
    let ex = ReportInput::example();
    let base = ReportInput::new("one section");
    type Set = fn(&mut ReportInput, &ReportInput);
    let cases: [(&str, Set); 9] = [
        ("key-numbers", |i, e| i.key_numbers = e.key_numbers.clone()),
        ("warnings", |i, e| i.warnings = e.warnings.clone()),
        ("traverse", |i, e| i.traverse = e.traverse.clone()),
        ("camera-poses", |i, e| {
            i.camera_pose_errors = e.camera_pose_errors.clone()
        }),
        ("terrain", |i, e| i.dem = e.dem.clone()),
        ("terrain-accuracy", |i, e| {
            i.terrain_errors = e.terrain_errors.clone()
        }),
        ("attitude", |i, e| i.attitude = e.attitude.clone()),
        ("timings", |i, e| i.timings = e.timings.clone()),
        ("config", |i, e| i.config = e.config.clone()),
    ];
    for (id, set) in cases {
        let mut input = base.clone();
        set(&mut input, &ex);
        let html = render(&input);
        parse(&html);
        for other in SECTIONS {
            assert_eq!(
                has_section(&html, other),
                other == id,
                "with only {id}: {other}"
            );
        }
    }
    // The site table alone makes the terrain section without a figure.
    let mut input = base.clone();
    input.sites = ex.sites.clone();
    let html = render(&input);
    assert!(
        has_section(&html, "terrain")
            && html.contains("Top-ranked sites")
            && !html.contains("<image")
    );
}

#[test]
fn a_run_without_truth_still_renders() {
    let mut input = ReportInput::example();
    let t = input.traverse.as_mut().unwrap();
    for s in &mut t.stations {
        s.truth = None;
        s.second = None;
    }
    for r in &mut input.attitude.as_mut().unwrap().rows {
        r.true_pitch_deg = None;
        r.true_roll_deg = None;
    }
    input.camera_pose_errors = None;
    input.terrain_errors = None;
    let html = render(&input);
    parse(&html);
    assert!(!html.contains("Error to truth"));
    assert!(html.contains("Estimate − telemetry"));
    assert!(!html.contains("Pitch true"), "no truth columns");
    assert!(
        !html.contains("Predicted against true pitch"),
        "no scatter without truth"
    );
    assert!(has_section(&html, "attitude"));
}

#[test]
fn non_finite_numbers_render_as_a_dash() {
    let mut input = ReportInput::example();
    input.key_numbers[0].value = Some(f64::NAN);
    input.key_numbers[1].value = Some(f64::INFINITY);
    input.key_numbers[2].value = None;
    let t = input.traverse.as_mut().unwrap();
    t.stations[1].covariance = Some(Cov2 {
        xx: f64::NAN,
        xy: 0.0,
        yy: 1e-4,
    });
    t.stations[2].telemetry = Some([f64::NAN, 3.0]);
    t.stations[3].truth = Some([f64::INFINITY, 0.0]);
    let pe = input.camera_pose_errors.as_mut().unwrap();
    pe.rows[0].cells[0].position_mm = Some(f64::NAN);
    pe.rows[1].cells[2].sigma0 = Some(f64::NEG_INFINITY);
    input.terrain_errors.as_mut().unwrap().rows[0].mae_mm = Some(f64::NAN);
    input.sites.as_mut().unwrap().rows[0][1] = TableValue::Number(f64::NAN);
    input.sites.as_mut().unwrap().rows[1][2] = TableValue::Empty;
    input.attitude.as_mut().unwrap().rows[0].true_pitch_deg = Some(f64::NAN);
    input.timings[0].seconds = Some(f64::INFINITY);
    input.dem.as_mut().unwrap().sites[0].yaw_deg = Some(f64::NAN);
    let html = render(&input);
    parse(&html);
    let text = without_data(&html);
    for bad in ["NaN", "inf<", ">inf", "-inf", "Infinity"] {
        assert!(!text.contains(bad), "{bad} in the page");
    }
    // The first three cards show a dash and no unit.
    let cards: Vec<&str> = text.split("<div class=\"card\">").skip(1).collect();
    for card in &cards[..3] {
        assert!(card.contains("<div class=\"value\">–</div>"), "{card}");
    }
    // The means row still averages the finite values (classical_tr δ: 6.9, 6.6, 7.1).
    assert!(text.contains(">6.87<"));
}

#[test]
fn caller_text_cannot_inject_markup() {
    let evil = "<script>alert('x')</script><img src=x onerror=alert(1)>\"&";
    let mut input = ReportInput::example();
    input.title = format!("</title>{evil}");
    input.subtitle = Some(evil.into());
    input.generator = Some(evil.into());
    input.date = Some(evil.into());
    input.key_numbers[0].label = evil.into();
    input.key_numbers[0].unit = Some(evil.into());
    input.key_numbers[0].detail = Some(evil.into());
    input.warnings.push(evil.into());
    input.config.push(ConfigEntry::new(evil, evil));
    let t = input.traverse.as_mut().unwrap();
    t.stations[0].name = evil.into();
    t.second_label = Some(evil.into());
    t.estimate_label = Some(evil.into());
    let pe = input.camera_pose_errors.as_mut().unwrap();
    pe.methods[0] = evil.into();
    pe.rows[0].station = evil.into();
    pe.caption = Some(evil.into());
    input.terrain_errors.as_mut().unwrap().rows[0].method = evil.into();
    input.terrain_errors.as_mut().unwrap().rows[0].band = evil.into();
    let s = input.sites.as_mut().unwrap();
    s.columns[0].name = evil.into();
    s.columns[0].unit = Some(evil.into());
    s.rows[0][0] = TableValue::Text(evil.into());
    let d = input.dem.as_mut().unwrap();
    d.paths[0].label = evil.into();
    d.caption = Some(evil.into());
    input.attitude.as_mut().unwrap().rows[0].label = evil.into();
    input.timings[0].stage = evil.into();
    let html = render(&input);
    let lower = html.to_lowercase();
    assert!(!lower.contains("<script"), "a script element got through");
    assert!(!lower.contains("<img"), "an img element got through");
    assert!(html.contains("&lt;script&gt;"));
    // Still one well-formed document: nothing closed an element early.
    let doc = parse(&html);
    assert_eq!(
        doc.descendants()
            .filter(|n| n.has_tag_name("title"))
            .count(),
        1
    );
    assert!(
        doc.descendants()
            .all(|n| !n.has_tag_name("script") && !n.has_tag_name("img"))
    );
}

#[test]
fn output_is_deterministic_and_survives_a_json_round_trip() {
    let input = ReportInput::example();
    let a = render(&input);
    let b = render(&input);
    assert!(a == b, "two renders differ");
    // serde_json may read a float back one ulp off; the page must not change.
    let json = serde_json::to_string(&input).unwrap();
    let back: ReportInput = serde_json::from_str(&json).unwrap();
    assert_eq!(back.title, input.title);
    assert!(back.dem.as_ref().unwrap().hillshade == input.dem.as_ref().unwrap().hillshade);
    assert!(render(&back) == a, "the page changed through JSON");
    // Only the title is required in JSON.
    let min: ReportInput = serde_json::from_str(r#"{"title": "t"}"#).unwrap();
    assert_eq!(min, ReportInput::new("t"));
    assert!(serde_json::from_str::<ReportInput>("{}").is_err());
}

#[test]
fn every_figure_is_well_formed_svg() {
    let html = render(&ReportInput::example());
    let mut n = 0;
    let mut rest = html.as_str();
    while let Some(i) = rest.find("<svg role=\"img\"") {
        let end = rest[i..].find("</svg>").expect("closed svg") + i + "</svg>".len();
        let svg = &rest[i..end];
        let doc = roxmltree::Document::parse(svg).expect("well-formed svg");
        assert_eq!(doc.root_element().tag_name().name(), "svg");
        assert!(doc.root_element().attribute("viewBox").is_some());
        n += 1;
        rest = &rest[end..];
    }
    assert_eq!(n, 4);
}

fn debase64(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("bad base64 {c}"),
    };
    let bytes: Vec<u8> = s.bytes().filter(|c| *c != b'=').map(val).collect();
    let mut out = Vec::new();
    for chunk in bytes.chunks(4) {
        let mut v = 0u32;
        for (k, b) in chunk.iter().enumerate() {
            v |= u32::from(*b) << (18 - 6 * k);
        }
        for k in 0..chunk.len() - 1 {
            out.push((v >> (16 - 8 * k)) as u8);
        }
    }
    out
}

#[test]
fn the_dem_is_drawn_north_up_at_its_georeference() {
    // 20 rows × 30 cols of 0.1 m; row 0 (north) white, the rest black.
    let (rows, cols, cell) = (20usize, 30usize, 0.1);
    let mut pixels = vec![0u8; rows * cols];
    pixels[..cols].fill(255);
    let origin = [5.0, -1.0];
    // A site at the centre of the north-east cell (0, cols − 1).
    let ne = [origin[0], origin[1] + (cols - 1) as f64 * cell];
    let mut input = ReportInput::new("north up");
    input.dem = Some(DemMap {
        hillshade: Raster {
            rows,
            cols,
            channels: 1,
            pixels,
        },
        origin,
        cell_m: cell,
        sites: vec![SiteMarker {
            rank: 1,
            position: ne,
            yaw_deg: None,
        }],
        ..DemMap::default()
    });
    let html = render(&input);
    let doc = parse(&html);
    let img = doc.descendants().find(|n| n.has_tag_name("image")).unwrap();
    let f = |a: &str| img.attribute(a).unwrap().parse::<f64>().unwrap();
    let (x, y, w, h) = (f("x"), f("y"), f("width"), f("height"));
    // Equal scale: the image keeps the raster's aspect.
    assert!(
        ((w / h) - (cols as f64 / rows as f64)).abs() < 0.02,
        "{w} × {h}"
    );
    // The embedded PNG is the raster as given: its top row is the white north row.
    let href = img.attribute("href").unwrap();
    let png = debase64(href.strip_prefix("data:image/png;base64,").unwrap());
    let back = image::load_from_memory(&png).unwrap().to_luma8();
    assert_eq!(back.dimensions(), (cols as u32, rows as u32));
    assert_eq!(back.get_pixel(3, 0).0[0], 255);
    assert_eq!(back.get_pixel(3, 1).0[0], 0);
    // The site marker sits on the north-east cell.
    let disc = doc
        .descendants()
        .find(|n| n.has_tag_name("circle") && n.attribute("r") == Some("9"))
        .unwrap();
    let cx: f64 = disc.attribute("cx").unwrap().parse().unwrap();
    let cy: f64 = disc.attribute("cy").unwrap().parse().unwrap();
    let (ex, ey) = (
        x + w * (cols as f64 - 0.5) / cols as f64,
        y + h * 0.5 / rows as f64,
    );
    assert!(
        (cx - ex).abs() <= 1.5 && (cy - ey).abs() <= 1.5,
        "({cx}, {cy}) vs ({ex}, {ey})"
    );
}

/// A hillshade-like raster with pseudo-random texture (compresses worse than a real one).
fn textured(rows: usize, cols: usize) -> Raster {
    let mut s = 0x9E37_79B9_7F4A_7C15u64;
    let pixels = (0..rows * cols)
        .map(|i| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let (r, c) = ((i / cols) as f64, (i % cols) as f64);
            let base = 128.0 + 60.0 * (r / 37.0).sin() * (c / 23.0).cos();
            (base + (s % 24) as f64 - 12.0).clamp(0.0, 255.0) as u8
        })
        .collect();
    Raster {
        rows,
        cols,
        channels: 1,
        pixels,
    }
}

#[test]
fn a_500_px_hillshade_keeps_the_page_under_1_mb() {
    for n in [500usize, 1700] {
        let mut input = ReportInput::example();
        let d = input.dem.as_mut().unwrap();
        d.hillshade = textured(n, n);
        d.cell_m = 10.0 / n as f64;
        d.feasible = Some((0..n * n).map(|i| (i / n + i % n) % 7 < 4).collect());
        let html = render(&input);
        eprintln!("{n} × {n} hillshade: page {} bytes", html.len());
        assert!(html.len() < 1_000_000, "{n} px: {} bytes", html.len());
        if n > 800 {
            assert!(html.contains("Embedded at 1/3 resolution"));
        }
    }
}

#[test]
fn inconsistent_tables_and_rasters_are_errors() {
    let mut input = ReportInput::example();
    input.camera_pose_errors.as_mut().unwrap().rows[2]
        .cells
        .pop();
    assert_eq!(
        render_html(&input),
        Err(ReportError::Table {
            table: "camera_pose_errors",
            row: 2,
            expected: 3,
            got: 2
        })
    );
    let mut input = ReportInput::example();
    input.sites.as_mut().unwrap().rows[1].push(TableValue::Empty);
    assert!(matches!(
        render_html(&input),
        Err(ReportError::Table {
            table: "sites",
            row: 1,
            ..
        })
    ));
    let mut input = ReportInput::example();
    input.dem.as_mut().unwrap().hillshade.pixels.truncate(10);
    let e = render_html(&input).unwrap_err();
    assert!(matches!(e, ReportError::BadRaster(_)));
    assert!(e.to_string().contains("bytes"), "{e}");
}
