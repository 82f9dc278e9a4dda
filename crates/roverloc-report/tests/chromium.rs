//! Issue 12, item 4: the example report opens in headless Chromium (Debian's `chromium`) and
//! renders with its figures: a screenshot is taken and is not blank, the header's styling is
//! applied, the live DOM holds the four SVG figures and the two embedded rasters, and
//! Chromium logs no console message (a control page under the report's Content-Security-Policy
//! that tries a network image and an inline script shows that both are refused and that the
//! console check does see such refusals).
//!
//! The browser is `$ROVERLOC_CHROMIUM` when set, else `/usr/bin/chromium`, else `chromium` on
//! `PATH`. Skips with a message when it is absent, unless
//! `ROVERLOC_REQUIRE_CHROMIUM=1` (set by `.ci/run`), which turns the skip into a failure.
//! `ROVERLOC_REPORT_SCREENSHOT=path.png` keeps the screenshot (the user guide's image comes
//! from it; `ROVERLOC_REPORT_WINDOW=1280,1600` sets the window size).

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Flags for a root, offline, headless run (`.library` env notes: without the
/// background-networking flags Chromium keeps trying closed network connections).
const FLAGS: [&str; 11] = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
    "--enable-logging=stderr",
    "--v=0",
];

fn find_chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("ROVERLOC_CHROMIUM") {
        let p = PathBuf::from(p);
        return p.exists().then_some(p);
    }
    let fixed = Path::new("/usr/bin/chromium");
    if fixed.exists() {
        return Some(fixed.to_path_buf());
    }
    std::env::var_os("PATH").and_then(|p| {
        std::env::split_paths(&p)
            .map(|d| d.join("chromium"))
            .find(|c| c.exists())
    })
}

struct Run {
    stdout: String,
    stderr: String,
    success: bool,
}

/// Runs Chromium on `url` with a fresh profile under `dir`, killing it after `limit`.
fn chromium(
    bin: &Path,
    dir: &Path,
    tag: &str,
    extra: &[String],
    url: &str,
    limit: Duration,
) -> Run {
    let profile = dir.join(format!("profile-{tag}"));
    let mut child = Command::new(bin)
        .args(FLAGS)
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(extra)
        .arg(url)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start chromium");
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let t_out = std::thread::spawn(move || {
        let mut s = String::new();
        out.read_to_string(&mut s).ok();
        s
    });
    let t_err = std::thread::spawn(move || {
        let mut s = String::new();
        err.read_to_string(&mut s).ok();
        s
    });
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait for chromium") {
            break Some(s);
        }
        if start.elapsed() > limit {
            child.kill().ok();
            child.wait().ok();
            break None;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let run = Run {
        stdout: t_out.join().unwrap_or_default(),
        stderr: t_err.join().unwrap_or_default(),
        success: status.is_some_and(|s| s.success()),
    };
    assert!(
        status.is_some(),
        "chromium ({tag}) ran past {limit:?}; stderr:\n{}",
        run.stderr
    );
    run
}

/// A scratch folder removed when the test ends, pass or fail.
struct Scratch(PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        std::fs::remove_dir_all(&self.0).ok();
    }
}

/// Console messages Chromium logged (`…:CONSOLE(line)] "message", source: …`).
fn console_lines(stderr: &str) -> Vec<&str> {
    stderr.lines().filter(|l| l.contains(":CONSOLE")).collect()
}

#[test]
fn the_example_report_renders_in_headless_chromium() {
    let Some(bin) = find_chromium() else {
        if std::env::var("ROVERLOC_REQUIRE_CHROMIUM").as_deref() == Ok("1") {
            panic!(
                "ROVERLOC_REQUIRE_CHROMIUM=1 but no chromium ($ROVERLOC_CHROMIUM, /usr/bin/chromium or on PATH)"
            );
        }
        eprintln!(
            "SKIPPED: chromium not installed (apt-get install chromium); set ROVERLOC_REQUIRE_CHROMIUM=1 to make this a failure"
        );
        return;
    };
    let dir = std::env::temp_dir().join(format!("roverloc-report-chromium-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let _scratch = Scratch(dir.clone());
    let report = dir.join("report.html");
    let html = roverloc_report::render_html(&roverloc_report::ReportInput::example()).unwrap();
    std::fs::write(&report, &html).unwrap();
    let url = format!("file://{}", report.display());
    let limit = Duration::from_secs(90);

    // The console check can fail: a page with the report's Content-Security-Policy that tries
    // to load a network image and run a script logs both refusals.
    let control = dir.join("control.html");
    let csp = html
        .lines()
        .find(|l| l.contains("Content-Security-Policy"))
        .expect("the report sets a CSP");
    std::fs::write(
        &control,
        format!(
            "<!DOCTYPE html><html><head>{csp}</head><body><img src=\"http://example.invalid/x.png\"/><script>document.title = 'ran';</script></body></html>"
        ),
    )
    .unwrap();
    let run = chromium(
        &bin,
        &dir,
        "control",
        &["--dump-dom".into()],
        &format!("file://{}", control.display()),
        limit,
    );
    let refused = console_lines(&run.stderr);
    assert!(
        refused.iter().any(|l| l.contains("img-src"))
            && refused.iter().any(|l| l.contains("inline script")),
        "the control page's blocked image and script were not logged; the console check would see nothing:\n{}",
        run.stderr
    );
    assert!(
        !run.stdout.contains("<title>ran</title>"),
        "the CSP did not block the script"
    );

    // Screenshot.
    let window = std::env::var("ROVERLOC_REPORT_WINDOW").unwrap_or_else(|_| "1280,2400".into());
    let (ww, wh): (u32, u32) = {
        let mut it = window
            .split(',')
            .map(|v| v.trim().parse::<u32>().expect("ROVERLOC_REPORT_WINDOW=W,H"));
        (it.next().unwrap(), it.next().unwrap())
    };
    let shot = dir.join("screenshot.png");
    let run = chromium(
        &bin,
        &dir,
        "shot",
        &[
            format!("--window-size={ww},{wh}"),
            format!("--screenshot={}", shot.display()),
        ],
        &url,
        limit,
    );
    assert!(run.success, "chromium --screenshot failed:\n{}", run.stderr);
    let console = console_lines(&run.stderr);
    assert!(
        console.is_empty(),
        "console messages while rendering the report:\n{}",
        console.join("\n")
    );
    let img = image::open(&shot).expect("screenshot PNG").to_luma8();
    assert_eq!(img.dimensions(), (ww, wh));
    let px = img.as_raw();
    let mean = px.iter().map(|v| f64::from(*v)).sum::<f64>() / px.len() as f64;
    let var = px
        .iter()
        .map(|v| (f64::from(*v) - mean).powi(2))
        .sum::<f64>()
        / px.len() as f64;
    assert!(
        var.sqrt() > 20.0,
        "screenshot looks blank: luma σ {:.1}",
        var.sqrt()
    );
    let distinct = {
        let mut seen = [false; 256];
        px.iter().for_each(|v| seen[*v as usize] = true);
        seen.iter().filter(|s| **s).count()
    };
    assert!(
        distinct > 64,
        "only {distinct} grey levels: figures missing?"
    );
    // The header band is dark (inline CSS applied) and the page background light.
    assert!(img.get_pixel(8, 8).0[0] < 70, "header not styled");
    assert!(
        img.get_pixel(8, wh - 8).0[0] > 200,
        "page background not light"
    );
    if let Ok(keep) = std::env::var("ROVERLOC_REPORT_SCREENSHOT") {
        std::fs::copy(&shot, &keep).expect("copy the screenshot");
        eprintln!("screenshot kept at {keep}");
    }

    // The live DOM has the figures.
    let run = chromium(&bin, &dir, "dom", &["--dump-dom".into()], &url, limit);
    assert!(run.success, "chromium --dump-dom failed:\n{}", run.stderr);
    let console = console_lines(&run.stderr);
    assert!(
        console.is_empty(),
        "console messages:\n{}",
        console.join("\n")
    );
    let dom = &run.stdout;
    assert_eq!(
        dom.matches("<svg role=\"img\"").count(),
        4,
        "SVG figures in the DOM"
    );
    assert_eq!(
        dom.matches("<image ").count(),
        2,
        "embedded rasters in the DOM"
    );
    for id in [
        "traverse",
        "camera-poses",
        "terrain",
        "terrain-accuracy",
        "attitude",
        "timings",
    ] {
        assert!(
            dom.contains(&format!("id=\"{id}\"")),
            "section {id} not in the DOM"
        );
    }
}
