//! `modrob reproduce --quick` end to end: every experiment of the registry is in the report, with
//! a verdict, its metrics file and (when it ran) its plot; the page is self-contained; and a real
//! browser (headless Chromium) renders it: every figure has a non-zero size, the page logs no
//! console error, and the summary table has one row per experiment.
//!
//! The browser is driven through Chromium's own command line (`--dump-dom` after running a check
//! script appended to a copy of the page, console messages on stderr) rather than through a
//! DevTools client crate: `headless_chrome`'s build dependency `auto_generate_cdp` pulls in `ureq`
//! with rustls on aws-lc-sys, a C library build that the README's test command must not need.
//! Chromium comes from `.ci/run` (Debian package `chromium`); with `CI` set a missing browser
//! fails the test, without it the browser part is skipped with a message.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn modrob(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_modrob")).args(args).output().unwrap()
}

fn chromium() -> Option<PathBuf> {
    ["chromium", "chromium-browser", "google-chrome"].iter().find_map(|name| {
        let out = Command::new("sh").arg("-c").arg(format!("command -v {name}")).output().ok()?;
        let p = String::from_utf8_lossy(&out.stdout).trim().to_string();
        (out.status.success() && !p.is_empty()).then(|| PathBuf::from(p))
    })
}

/// Collects errors from the start of the page (inserted first in `<head>`).
const HEAD_PROBE: &str = r#"<script>
window.__modrobErrors = [];
window.addEventListener('error', function (e) { window.__modrobErrors.push('error: ' + (e.message || (e.target && (e.target.src || e.target.href)) || e.type)); }, true);
(function () { var orig = console.error; console.error = function () { window.__modrobErrors.push('console.error: ' + Array.prototype.join.call(arguments, ' ')); orig.apply(console, arguments); }; })();
</script>"#;

/// Measures the rendered page (appended at the end of `<body>`, so the layout is complete).
const BODY_PROBE: &str = r#"<script>
(function () {
  var figs = Array.prototype.map.call(document.querySelectorAll('figure.plot svg'), function (s) { var r = s.getBoundingClientRect(); return [r.width, r.height]; });
  var rows = document.querySelectorAll('#summary-table tbody tr').length;
  var pre = document.createElement('pre');
  pre.id = 'modrob-check';
  pre.textContent = JSON.stringify({ figs: figs, rows: rows, sections: document.querySelectorAll('section').length, errors: window.__modrobErrors });
  document.body.appendChild(pre);
})();
</script>"#;

/// Renders `page` in headless Chromium and returns the probe's JSON and Chromium's stderr.
fn render(browser: &Path, page: &Path) -> (Value, String) {
    let html = std::fs::read_to_string(page).unwrap();
    let probed = html.replacen("<head>", &format!("<head>{HEAD_PROBE}"), 1).replacen(
        "</body>",
        &format!("{BODY_PROBE}</body>"),
        1,
    );
    let copy = page.with_file_name("report-probe.html");
    std::fs::write(&copy, probed).unwrap();
    let profile = page.with_file_name("chromium-profile");
    let out = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-dev-shm-usage",
            "--disable-gpu",
            "--no-first-run",
            "--enable-logging=stderr",
            "--v=0",
            &format!("--user-data-dir={}", profile.display()),
            "--dump-dom",
            &format!("file://{}", copy.display()),
        ])
        .output()
        .expect("chromium runs");
    let dom = String::from_utf8_lossy(&out.stdout).to_string();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    let start = dom.find("<pre id=\"modrob-check\">").unwrap_or_else(|| panic!("no probe output; stderr:\n{stderr}"));
    let body = &dom[start + "<pre id=\"modrob-check\">".len()..];
    let text = &body[..body.find("</pre>").unwrap()];
    let text = text.replace("&quot;", "\"").replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&");
    (serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}: {text}")), stderr)
}

#[test]
fn quick_reproduce_writes_every_experiment_and_chromium_renders_the_report() {
    let dir = std::env::temp_dir().join(format!("modrob-cli-reproduce-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let listed = modrob(&["reproduce", "--list"]);
    assert!(listed.status.success());
    let ids: Vec<String> = String::from_utf8_lossy(&listed.stdout)
        .lines()
        .map(|l| l.split_whitespace().next().unwrap().to_string())
        .collect();
    // The issue's coverage: Figs. 2.13–2.21, 3.6–3.14, 4.2–4.4, 4.6, 4.7, 4.9–4.13, the timings.
    let mut want: Vec<String> = (13..=21).map(|k| format!("fig2.{k}")).collect();
    want.extend((6..=14).map(|k| format!("fig3.{k}")));
    want.extend([2, 3, 4, 6, 7, 9, 10, 11, 12, 13].map(|k| format!("fig4.{k}")));
    want.extend(["timing2.6.4", "timing3.6", "tab4.3"].map(String::from));
    for w in &want {
        assert!(ids.contains(w), "{w} missing from `modrob reproduce --list`: {ids:?}");
    }

    let out = modrob(&["reproduce", "--quick", "--seed", "1", "--json", "--out", dir.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let doc: Value = serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    let exps = doc["experiments"].as_array().unwrap();
    assert_eq!(exps.len(), ids.len());
    // Plain progress lines on a non-terminal stderr, one start and one end line per experiment.
    assert_eq!(stderr.lines().filter(|l| l.starts_with('[') && l.ends_with('…')).count(), ids.len(), "{stderr}");
    for (e, id) in exps.iter().zip(&ids) {
        assert_eq!(e["id"].as_str(), Some(id.as_str()));
        let verdict = e["verdict"].as_str().unwrap();
        assert!(["holds", "holds-in-part", "does-not-hold", "not-reproduced"].contains(&verdict), "{e}");
        assert!(!e["reason"].as_str().unwrap().is_empty() && !e["claim"].as_str().unwrap().is_empty(), "{e}");
        assert!(dir.join(format!("{id}.json")).exists());
        if verdict != "not-reproduced" {
            let svg = dir.join(format!("{id}.svg"));
            assert!(std::fs::read_to_string(&svg).unwrap().contains("<svg"), "{id}");
            assert!(e["metrics"].is_object(), "{e}");
            assert!(e["command"].as_str().unwrap().starts_with(&format!("modrob reproduce --only {id} ")), "{e}");
        }
    }
    let page_path = dir.join("report.html");
    let page = std::fs::read_to_string(&page_path).unwrap();
    // Self-contained: no script, no loaded resource (the SVG namespace URI is a name, not a fetch).
    for needle in ["<script", "src=", "<link", "href=\"http", "url(", "@import"] {
        assert!(!page.contains(needle), "report.html contains {needle:?}");
    }
    assert_eq!(page.matches("<tr class=").count(), ids.len());

    match chromium() {
        None if std::env::var_os("CI").is_some() => {
            panic!("CI is set but no chromium is installed (.ci/run installs it)")
        }
        None => eprintln!("skipping the browser check: chromium not installed"),
        Some(browser) => {
            let (probe, log) = render(&browser, &page_path);
            let plotted = exps.iter().filter(|e| e["verdict"] != "not-reproduced").count();
            let figs = probe["figs"].as_array().unwrap();
            assert_eq!(figs.len(), plotted, "{probe}");
            for f in figs {
                assert!(
                    f[0].as_f64().unwrap() > 100.0 && f[1].as_f64().unwrap() > 100.0,
                    "a figure rendered too small: {probe}"
                );
            }
            assert_eq!(probe["rows"].as_u64(), Some(ids.len() as u64), "{probe}");
            assert_eq!(probe["sections"].as_u64(), Some(ids.len() as u64), "{probe}");
            assert_eq!(probe["errors"].as_array().map(Vec::len), Some(0), "{probe}");
            // Chromium logs every console message of the page on stderr as `…:CONSOLE:…` (an
            // error as well as `console.error`, whatever the level says); the page logs nothing.
            let console: Vec<&str> = log.lines().filter(|l| l.contains(":CONSOLE")).collect();
            assert!(console.is_empty(), "console messages: {console:?}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
