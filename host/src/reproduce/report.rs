//! `report.html`: one static page, no external assets (every SVG inline, styles in the page, no
//! script): a summary table (figure, claim, verdict, key numbers), then per figure its plot, the
//! thesis's claim, our numbers, the verdict with its reason, the conditions and the command that
//! reproduces it; the seed and the versions at the top.

use super::{Ctx, Done, Verdict};
use std::fmt::Write;
use std::path::Path;

/// `s` with `&`, `<`, `>`, `"` escaped for HTML text and attributes.
pub fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            _ => o.push(c),
        }
    }
    o
}

fn verdict_class(v: Verdict) -> &'static str {
    match v {
        Verdict::Holds => "holds",
        Verdict::HoldsInPart => "part",
        Verdict::DoesNotHold => "fails",
        Verdict::NotReproduced | Verdict::Failed => "none",
    }
}

/// The SVG file's text without its XML declaration, to inline it.
fn inline_svg(path: &Path) -> Result<String, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let start = text.find("<svg").ok_or_else(|| format!("{}: not an SVG", path.display()))?;
    Ok(text[start..].to_string())
}

/// The page for `done`, run under `ctx` in `wall_s` s.
pub fn html(done: &[Done], ctx: &Ctx, wall_s: f64) -> Result<String, String> {
    let mut h = String::new();
    let count = |v: Verdict| done.iter().filter(|d| d.outcome.verdict == v).count();
    let _ = write!(
        h,
        r#"<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>modrob — reproducing Giusti (2018)</title>
<style>
body {{ font-family: sans-serif; max-width: 1000px; margin: 2em auto; color: #222; }}
table {{ border-collapse: collapse; width: 100%; }}
th, td {{ border: 1px solid #ccc; padding: 4px 6px; text-align: left; vertical-align: top; font-size: 14px; }}
th {{ background: #f0f0f0; }}
.holds {{ background: #d8f0d8; }} .part {{ background: #fff2c8; }} .fails {{ background: #f8d0d0; }} .none {{ background: #e8e8e8; }}
section {{ border-top: 2px solid #888; margin-top: 2em; }}
code {{ background: #f4f4f4; padding: 1px 3px; }}
svg {{ max-width: 100%; height: auto; }}
</style></head><body>
<h1>Reproducing Giusti (2018), chapters 2–4, in emulation</h1>
<p>modrob {version} · seed {seed} · {mode} · {n} experiments in {wall_s:.0} s ·
{holds} hold, {part} hold in part, {fails} do not hold, {none} not reproduced, {failed} failed.</p>
<p>Every number below was measured on the emulator (firmware nodes as threads, bit-timed CAN, a physics
plant built from the module chain) or on the thesis's own bus-free test beds; each section says which,
and under which conditions. Regenerate everything with <code>modrob reproduce --seed {seed}{quick}</code>.</p>
<h2 id="summary">Summary</h2>
<table id="summary-table"><thead><tr><th>figure</th><th>claim (thesis)</th><th>verdict</th><th>measured</th></tr></thead><tbody>
"#,
        version = env!("CARGO_PKG_VERSION"),
        seed = ctx.seed,
        mode = if ctx.quick { "quick (shortened runs)" } else { "full runs" },
        n = done.len(),
        holds = count(Verdict::Holds),
        part = count(Verdict::HoldsInPart),
        fails = count(Verdict::DoesNotHold),
        none = count(Verdict::NotReproduced),
        failed = count(Verdict::Failed),
        quick = if ctx.quick { " --quick" } else { "" },
    );
    for d in done {
        let _ = writeln!(
            h,
            r##"<tr class="{cls}"><td><a href="#{id}">{id}</a></td><td>{claim}</td><td>{verdict}</td><td>{measured}</td></tr>"##,
            cls = verdict_class(d.outcome.verdict),
            id = escape(d.id),
            claim = escape(d.claim),
            verdict = d.outcome.verdict.label(),
            measured = escape(&d.outcome.measured),
        );
    }
    h.push_str("</tbody></table>\n");
    for d in done {
        let _ = write!(
            h,
            "<section id=\"{id}\"><h2>{id}: {title}</h2>\n<p><b>Claim:</b> {claim}</p>\n",
            id = escape(d.id),
            title = escape(d.title),
            claim = escape(d.claim)
        );
        if let Some(svg) = &d.svg {
            let _ = writeln!(h, "<figure class=\"plot\">{}</figure>", inline_svg(svg)?);
        }
        let _ = write!(
            h,
            "<p class=\"{cls}\"><b>Verdict: {verdict}</b> — {reason}</p>\n<p><b>Measured:</b> {measured}</p>\n",
            cls = verdict_class(d.outcome.verdict),
            verdict = d.outcome.verdict.label(),
            reason = escape(&d.outcome.reason),
            measured = escape(&d.outcome.measured)
        );
        if !d.outcome.conditions.is_empty() {
            let _ = writeln!(h, "<p><b>Conditions:</b> {}</p>", escape(&d.outcome.conditions));
        }
        let _ = writeln!(
            h,
            "<p><b>Reproduce:</b> <code>{}</code> ({:.1} s; numbers in <code>{}.json</code>)</p></section>",
            escape(&d.command),
            d.wall_s,
            escape(d.id)
        );
    }
    h.push_str("</body></html>\n");
    Ok(h)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reproduce::Outcome;

    #[test]
    fn escape_leaves_no_markup() {
        assert_eq!(escape(r#"<a href="x">&</a>"#), "&lt;a href=&quot;x&quot;&gt;&amp;&lt;/a&gt;");
    }

    #[test]
    fn page_has_one_summary_row_per_experiment_and_escapes_text() {
        let mk = |id: &'static str, v| Done {
            id,
            title: "t <1>",
            claim: "c & d",
            outcome: Outcome { verdict: v, ..Outcome::not_reproduced("r") },
            command: format!("modrob reproduce --only {id}"),
            wall_s: 0.0,
            svg: None,
        };
        let done = [mk("a", Verdict::Holds), mk("b", Verdict::NotReproduced), mk("c", Verdict::DoesNotHold)];
        let page = html(&done, &Ctx::new(true, 7), 1.0).unwrap();
        assert_eq!(page.matches("<tr class=").count(), 3);
        assert!(page.contains("1 hold, 0 hold in part, 1 do not hold, 1 not reproduced"), "{page}");
        assert!(page.contains("t &lt;1&gt;") && !page.contains("t <1>"));
        assert!(!page.contains("<script") && !page.contains("http://") && !page.contains("https://"));
    }
}
