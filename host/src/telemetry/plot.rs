//! SVG plots of a run, in the style of Giusti (2018) Figs. 2.14–2.21: joint tracking errors,
//! error norm, joint torques and, for CLIK runs, task-space errors.
//!
//! Only the `plotters` SVG backend is used, without its `ttf` feature: no system font libraries
//! are needed (text is laid out by plotters' built-in naive font metrics and written as SVG
//! `<text>` elements, which the viewer renders with its own fonts).
//!
//! Long runs are downsampled to at most [`MAX_POINTS`] points per series (min/max per bucket, so
//! peaks survive); non-finite points (a diverged run) are left out, as are points ≤ 0 on a
//! logarithmic axis.
//!
//! | file | content | units |
//! | --- | --- | --- |
//! | `joint_errors.svg` | e_i(t) = q_d,i − q_i, one line per joint (Figs. 2.14/2.15) | rad (m) over s |
//! | `error_norm.svg` | ‖e‖(t); logarithmic y when it spans more than two decades | rad over s |
//! | `torques.svg` | τ_i(t), one line per joint | N·m (N) over s |
//! | `task_errors.svg` (CLIK runs) | top: CLIK position error and actual tool position error ‖p_d − p‖, m; bottom: CLIK orientation error, rad (Figs. 2.18–2.21) | m, rad over s |

use crate::telemetry::Sample;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// At most this many points are drawn per series.
pub const MAX_POINTS: usize = 2000;

/// Size of every plot, px.
pub const SIZE: (u32, u32) = (900, 540);

/// Line colours (the "tab10" palette), reused cyclically for more than ten series.
const COLORS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// What went wrong drawing a plot.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Nothing to plot (no samples, no series, or no finite points).
    #[error("nothing to plot: {0}")]
    Empty(String),
    /// The output directory could not be created.
    #[error("{}: {source}", path.display())]
    Io {
        /// The directory or file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// plotters failed to draw or write the file.
    #[error("{}: drawing failed: {msg}", path.display())]
    Draw {
        /// The file.
        path: PathBuf,
        /// plotters' message.
        msg: String,
    },
}

/// Draws the standard plots of a run into `dir` (created if missing) and returns the files
/// written: `joint_errors.svg`, `error_norm.svg`, `torques.svg`, `torque_norm.svg` (‖u‖), when
/// any sample has task data `task_errors.svg`, and when the samples carry an IA law's \[Φ\]
/// one `phiJ.svg` per joint J with \[Φ_J\]'s bounds and, when `w` is given (one row per sample,
/// NaN where unknown: [`crate::telemetry::enclosure::perturbations`]), the true perturbation
/// w_J (Figs. 3.6–3.13). `title` heads every plot (e.g. the assembly and controller).
///
/// Errors: [`PlotError::Empty`] for no samples (or no joints); I/O and drawing errors.
pub fn plot_run(
    dir: &Path,
    samples: &[Sample],
    title: &str,
    w: Option<&[[f64; crate::model::MAX_DOF]]>,
) -> Result<Vec<PathBuf>, PlotError> {
    let n = samples.iter().map(|s| s.n).max().unwrap_or(0).min(crate::model::MAX_DOF);
    if samples.is_empty() || n == 0 {
        return Err(PlotError::Empty(format!("{title}: no samples with joints")));
    }
    std::fs::create_dir_all(dir).map_err(|source| PlotError::Io { path: dir.into(), source })?;
    let mut files = Vec::new();

    let per_joint = |f: &dyn Fn(&Sample, usize) -> f64| -> Vec<(String, Vec<(f64, f64)>)> {
        (0..n)
            .map(|i| {
                let pts = samples.iter().filter(|s| i < s.n).map(|s| (s.t, f(s, i))).collect();
                (format!("joint {}", i + 1), pts)
            })
            .collect()
    };

    let p = dir.join("joint_errors.svg");
    let series = per_joint(&|s, i| s.e[i]);
    plot_series(&p, &format!("{title}: joint tracking errors"), "t [s]", "e = q_d − q [rad]", &as_refs(&series))?;
    files.push(p);

    let p = dir.join("error_norm.svg");
    let norm: Vec<(f64, f64)> = samples.iter().map(|s| (s.t, s.err_norm())).collect();
    let log = spans_decades(&norm, 2.0);
    draw_file(
        &p,
        &format!("{title}: tracking error norm"),
        &[Panel { x_label: "t [s]", y_label: "‖e‖ [rad]", series: &[("‖e‖", norm)], log_y: log }],
    )?;
    files.push(p);

    let p = dir.join("torques.svg");
    let series = per_joint(&|s, i| s.tau[i]);
    plot_series(&p, &format!("{title}: joint torques"), "t [s]", "τ [N·m]", &as_refs(&series))?;
    files.push(p);

    let p = dir.join("torque_norm.svg");
    let norm: Vec<(f64, f64)> =
        samples.iter().map(|s| (s.t, s.tau[..s.n].iter().map(|x| x * x).sum::<f64>().sqrt())).collect();
    plot_series(&p, &format!("{title}: command norm"), "t [s]", "‖u‖ [N·m]", &[("‖u‖", norm)])?;
    files.push(p);

    if samples.iter().any(|s| s.phi.is_some()) {
        for j in 0..n {
            let pick = |f: &dyn Fn(usize, &Sample) -> Option<f64>| -> Vec<(f64, f64)> {
                samples.iter().enumerate().filter_map(|(k, s)| f(k, s).map(|v| (s.t, v))).collect()
            };
            let lo = pick(&|_, s| s.phi.as_ref().filter(|_| j < s.n).map(|r| r.phi[j].lo));
            let hi = pick(&|_, s| s.phi.as_ref().filter(|_| j < s.n).map(|r| r.phi[j].hi));
            let mut series = vec![("Φ lower", lo), ("Φ upper", hi)];
            let what = match w {
                Some(w) => {
                    series.push((
                        "w at the truth",
                        pick(&|k, s| w.get(k).map(|row| row[j]).filter(|v| v.is_finite() && j < s.n)),
                    ));
                    format!("[Φ_{}] and w_{} at the truth", j + 1, j + 1)
                }
                None => format!("[Φ_{}]", j + 1),
            };
            let p = dir.join(format!("phi{}.svg", j + 1));
            plot_series(&p, &format!("{title}: {what}"), "t [s]", "N·m", &series)?;
            files.push(p);
        }
    }

    let tasks: Vec<(f64, &crate::telemetry::TaskSample)> =
        samples.iter().filter_map(|s| s.task.as_ref().map(|ts| (s.t, ts))).collect();
    if !tasks.is_empty() {
        let p = dir.join("task_errors.svg");
        let clik_pos: Vec<_> = tasks.iter().map(|(t, ts)| (*t, ts.clik_pos_err)).collect();
        let tool_pos: Vec<_> = tasks.iter().map(|(t, ts)| (*t, ts.tool_pos_err())).collect();
        let clik_ori: Vec<_> = tasks.iter().map(|(t, ts)| (*t, ts.clik_ori_err)).collect();
        let pos_series = [("CLIK position error", clik_pos), ("tool position error ‖p_d − p‖", tool_pos)];
        let pos_log = pos_series.iter().all(|(_, s)| spans_decades(s, 2.0));
        let ori_series = [("CLIK orientation error", clik_ori)];
        let ori_log = spans_decades(&ori_series[0].1, 2.0);
        draw_file(
            &p,
            &format!("{title}: task-space errors"),
            &[
                Panel { x_label: "t [s]", y_label: "position error [m]", series: &pos_series, log_y: pos_log },
                Panel { x_label: "t [s]", y_label: "orientation error [rad]", series: &ori_series, log_y: ori_log },
            ],
        )?;
        files.push(p);
    }
    Ok(files)
}

/// Draws one SVG line plot at `path`: one line per `(name, points)` series, points `(x, y)` in
/// the caller's units (name them in `x_label`/`y_label`), with a legend. For figures beyond
/// [`plot_run`]'s, e.g. comparing controllers or assemblies (Figs. 2.16/2.17).
///
/// Errors: [`PlotError::Empty`] when no series has a finite point; drawing errors.
pub fn plot_series(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(&str, Vec<(f64, f64)>)],
) -> Result<(), PlotError> {
    draw_file(path, title, &[Panel { x_label, y_label, series, log_y: false }])
}

/// One panel of [`plot_panels`]: its axes and series, owned.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct PanelSpec {
    /// x axis label with unit.
    pub x_label: String,
    /// y axis label with unit.
    pub y_label: String,
    /// Logarithmic y axis (points with y ≤ 0 are left out).
    pub log_y: bool,
    /// `(name, points)` per line.
    pub series: Vec<(String, Vec<(f64, f64)>)>,
}

/// Draws the panels stacked top to bottom into one SVG at `path` (height grows with the number
/// of panels), e.g. a thesis figure's error-norm and torque rows (`modrob reproduce`).
///
/// Errors: [`PlotError::Empty`] when no panel has a finite point; drawing errors.
pub fn plot_panels(path: &Path, title: &str, panels: &[PanelSpec]) -> Result<(), PlotError> {
    let refs: Vec<Vec<_>> = panels.iter().map(|p| as_refs(&p.series)).collect();
    let ps: Vec<Panel> = panels
        .iter()
        .zip(&refs)
        .map(|(p, r)| Panel { x_label: &p.x_label, y_label: &p.y_label, series: r, log_y: p.log_y })
        .collect();
    let height = SIZE.1.max(300 * panels.len() as u32);
    draw_file_sized(path, title, &ps, (SIZE.0, height))
}

/// Reduces `pts` to at most `max` points: per bucket its minimum and maximum (by y), in x
/// order, so that peaks survive. Non-finite points are dropped first.
pub fn downsample(pts: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    let pts: Vec<(f64, f64)> = pts.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite()).collect();
    if pts.len() <= max || max < 2 {
        return pts;
    }
    let buckets = max / 2;
    let mut out = Vec::with_capacity(max);
    for b in 0..buckets {
        let lo = b * pts.len() / buckets;
        let hi = ((b + 1) * pts.len() / buckets).max(lo + 1);
        let chunk = &pts[lo..hi];
        let (mut imin, mut imax) = (0, 0);
        for (i, p) in chunk.iter().enumerate() {
            if p.1 < chunk[imin].1 {
                imin = i;
            }
            if p.1 > chunk[imax].1 {
                imax = i;
            }
        }
        let (a, c) = (imin.min(imax), imin.max(imax));
        out.push(chunk[a]);
        if c != a {
            out.push(chunk[c]);
        }
    }
    out
}

fn as_refs(series: &[(String, Vec<(f64, f64)>)]) -> Vec<(&str, Vec<(f64, f64)>)> {
    series.iter().map(|(n, p)| (n.as_str(), p.clone())).collect()
}

/// True when the positive finite y values span more than `decades` decades.
fn spans_decades(pts: &[(f64, f64)], decades: f64) -> bool {
    let ys = pts.iter().map(|p| p.1).filter(|y| y.is_finite() && *y > 0.0);
    let (lo, hi) = ys.fold((f64::INFINITY, 0.0f64), |(lo, hi), y| (lo.min(y), hi.max(y)));
    hi > 0.0 && lo.is_finite() && (hi / lo).log10() > decades
}

struct Panel<'a> {
    x_label: &'a str,
    y_label: &'a str,
    series: &'a [(&'a str, Vec<(f64, f64)>)],
    log_y: bool,
}

/// The prepared data of a panel: downsampled series and the axis ranges.
struct Prepared {
    series: Vec<(String, Vec<(f64, f64)>)>,
    x: (f64, f64),
    y: (f64, f64),
}

fn prepare(p: &Panel) -> Option<Prepared> {
    let series: Vec<(String, Vec<(f64, f64)>)> = p
        .series
        .iter()
        .map(|(name, pts)| {
            let mut d = downsample(pts, MAX_POINTS);
            if p.log_y {
                d.retain(|(_, y)| *y > 0.0);
            }
            (name.to_string(), d)
        })
        .collect();
    let all = || series.iter().flat_map(|(_, d)| d.iter());
    all().next()?;
    let (x0, x1) = all().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), q| (a.min(q.0), b.max(q.0)));
    let (y0, y1) = all().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), q| (a.min(q.1), b.max(q.1)));
    let x = if x1 > x0 { (x0, x1) } else { (x0 - 0.5, x0 + 0.5) };
    let y = if p.log_y {
        if y1 > y0 {
            (y0 / 1.5, y1 * 1.5)
        } else {
            (y0 / 10.0, y0 * 10.0)
        }
    } else if y1 > y0 {
        let m = 0.05 * (y1 - y0);
        (y0 - m, y1 + m)
    } else {
        let m = if y0 == 0.0 { 1.0 } else { 0.1 * y0.abs() };
        (y0 - m, y0 + m)
    };
    Some(Prepared { series, x, y })
}

fn draw_file(path: &Path, title: &str, panels: &[Panel]) -> Result<(), PlotError> {
    draw_file_sized(path, title, panels, SIZE)
}

fn draw_file_sized(path: &Path, title: &str, panels: &[Panel], size: (u32, u32)) -> Result<(), PlotError> {
    let prepared: Vec<Option<Prepared>> = panels.iter().map(prepare).collect();
    if prepared.iter().all(Option::is_none) {
        return Err(PlotError::Empty(format!("{title}: no finite points")));
    }
    let derr = |msg: String| PlotError::Draw { path: path.into(), msg };
    let root = SVGBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| derr(e.to_string()))?;
    let body = root.titled(title, ("sans-serif", 22)).map_err(|e| derr(e.to_string()))?;
    let areas = body.split_evenly((panels.len().max(1), 1));
    for ((panel, prep), area) in panels.iter().zip(&prepared).zip(&areas) {
        match prep {
            Some(prep) => draw_panel(area, panel, prep).map_err(derr)?,
            None => {
                area.draw(&Text::new(format!("{}: no data", panel.y_label), (20, 20), ("sans-serif", 16).into_font()))
                    .map_err(|e| derr(e.to_string()))?;
            }
        }
    }
    root.present().map_err(|e| derr(e.to_string()))?;
    Ok(())
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, panel: &Panel, prep: &Prepared) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let mut builder = ChartBuilder::on(area);
    builder.margin(12).x_label_area_size(40).y_label_area_size(70);
    let (x0, x1) = prep.x;
    let (y0, y1) = prep.y;
    macro_rules! body {
        ($chart:expr) => {{
            let mut chart = $chart.map_err(|e| e.to_string())?;
            chart
                .configure_mesh()
                .x_desc(panel.x_label)
                .y_desc(panel.y_label)
                .y_label_formatter(&|v: &f64| format!("{v:.2e}"))
                .draw()
                .map_err(|e| e.to_string())?;
            for (i, (name, pts)) in prep.series.iter().enumerate() {
                let color = COLORS[i % COLORS.len()];
                chart
                    .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(1)))
                    .map_err(|e| e.to_string())?
                    .label(name.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(|e| e.to_string())?;
        }};
    }
    if panel.log_y {
        body!(builder.build_cartesian_2d(x0..x1, (y0..y1).log_scale()));
    } else {
        body!(builder.build_cartesian_2d(x0..x1, y0..y1));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::telemetry::TaskSample;

    fn tmpdir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("modrob-plot-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn run(len: usize, task: bool) -> Vec<Sample> {
        (0..len)
            .map(|k| {
                let t = k as f64 * 1e-3;
                let mut s = Sample::zero(3);
                s.t = t;
                s.cycle = k as u64;
                for i in 0..3 {
                    s.e[i] = 1e-2 * (-(t * (i + 1) as f64)).exp() * (10.0 * t).sin();
                    s.tau[i] = (i as f64 + 1.0) * (3.0 * t).cos();
                }
                if task {
                    s.task = Some(TaskSample {
                        pos_d: [0.5, 0.0, 0.3],
                        quat_d: [1.0, 0.0, 0.0, 0.0],
                        pos: [0.5 + 1e-3 * (-t).exp(), 0.0, 0.3],
                        quat: [1.0, 0.0, 0.0, 0.0],
                        clik_pos_err: 1e-4 * (-5.0 * t).exp(),
                        clik_ori_err: 1e-3 * (-5.0 * t).exp(),
                    });
                }
                s
            })
            .collect()
    }

    fn check_svg(p: &Path, title: &str) -> String {
        let s = std::fs::read_to_string(p).unwrap();
        assert!(s.trim_start().starts_with("<svg"), "{}: {}", p.display(), &s[..s.len().min(80)]);
        assert!(s.contains("<polyline") || s.contains("<path"), "{}: no line", p.display());
        assert!(s.contains("<text"), "{}: no text", p.display());
        assert!(s.contains(title), "{}: no title {title:?}", p.display());
        s
    }

    #[test]
    fn plot_run_writes_joint_norm_and_torque_plots() {
        let d = tmpdir("run");
        let files = plot_run(&d, &run(5000, false), "kit IV, inverse dynamics", None).unwrap();
        let names: Vec<_> = files.iter().map(|f| f.file_name().unwrap().to_str().unwrap().to_string()).collect();
        assert_eq!(names, ["joint_errors.svg", "error_norm.svg", "torques.svg", "torque_norm.svg"]);
        for f in &files {
            let s = check_svg(f, "kit IV, inverse dynamics");
            assert!(s.len() < 400_000, "{}: {} bytes", f.display(), s.len());
        }
        let s = std::fs::read_to_string(&files[0]).unwrap();
        for j in ["joint 1", "joint 2", "joint 3", "t [s]"] {
            assert!(s.contains(j), "joint_errors.svg lacks {j:?}");
        }
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn plot_run_adds_task_errors_for_clik_runs() {
        let d = tmpdir("task");
        let files = plot_run(&d, &run(300, true), "CLIK circle", None).unwrap();
        assert_eq!(files.len(), 5);
        let s = check_svg(&files[4], "CLIK circle");
        assert!(files[4].ends_with("task_errors.svg"));
        assert!(s.contains("CLIK orientation error") && s.contains("CLIK position error"));
        std::fs::remove_dir_all(&d).unwrap();
    }

    /// An IA law's samples get one \[Φ_J\] file per joint, with w when it is known.
    #[test]
    fn plot_run_draws_phi_per_joint_with_w_when_given() {
        use crate::interval::Interval;
        let mut samples = run(400, false);
        let mut w = Vec::new();
        for s in samples.iter_mut() {
            let mut rec = crate::control::PhiRecord::default();
            for j in 0..3 {
                rec.phi[j] = Interval::new(-1.0 - s.t, 2.0 + s.t);
            }
            s.phi = Some(rec);
            w.push([0.5; crate::model::MAX_DOF]);
        }
        let d = tmpdir("phi");
        let files = plot_run(&d, &samples, "lwa4p ia-id", Some(&w)).unwrap();
        let names: Vec<_> = files.iter().map(|f| f.file_name().unwrap().to_str().unwrap().to_string()).collect();
        assert_eq!(names[4..], ["phi1.svg", "phi2.svg", "phi3.svg"]);
        let s = check_svg(&files[5], "[Φ_2] and w_2 at the truth");
        assert!(s.contains("Φ lower") && s.contains("Φ upper") && s.contains("w at the truth"));
        let files = plot_run(&d, &samples, "lwa4p ia-id", None).unwrap();
        let s = check_svg(&files[4], "[Φ_1]");
        assert!(!s.contains("w at the truth"));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn empty_input_is_an_error() {
        let d = tmpdir("empty");
        assert!(matches!(plot_run(&d, &[], "x", None), Err(PlotError::Empty(_))));
        let p = d.join("e.svg");
        assert!(matches!(plot_series(&p, "x", "t", "y", &[]), Err(PlotError::Empty(_))));
        assert!(matches!(plot_series(&p, "x", "t", "y", &[("a", vec![])]), Err(PlotError::Empty(_))));
        assert!(matches!(plot_series(&p, "x", "t", "y", &[("a", vec![(0.0, f64::NAN)])]), Err(PlotError::Empty(_))));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn plot_series_compares_and_handles_flat_and_log() {
        let d = tmpdir("series");
        let p = d.join("cmp.svg");
        let a: Vec<_> = (0..100).map(|k| (k as f64, (k as f64).sin())).collect();
        plot_series(
            &p,
            "controllers compared",
            "t [s]",
            "‖e‖ [rad]",
            &[("PD", a.clone()), ("ID", vec![(0.0, 0.0), (99.0, 0.0)])],
        )
        .unwrap();
        let s = check_svg(&p, "controllers compared");
        assert!(s.contains("PD") && s.contains("ID"));
        let p = d.join("flat.svg");
        plot_series(&p, "one point", "t", "y", &[("c", vec![(1.0, 2.0)])]).unwrap();
        let p = d.join("log.svg");
        let l: Vec<_> = (1..100).map(|k| (k as f64, 10f64.powi(-k / 10))).collect();
        let panel = PanelSpec { x_label: "t".into(), y_label: "y".into(), log_y: true, series: vec![("l".into(), l)] };
        plot_panels(&p, "log axis", &[panel]).unwrap();
        check_svg(&p, "log axis");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn downsample_bounds_and_keeps_peaks() {
        let pts: Vec<_> = (0..100_000).map(|k| (k as f64, if k == 54_321 { 9.0 } else { 0.0 })).collect();
        let d = downsample(&pts, MAX_POINTS);
        assert!(d.len() <= MAX_POINTS);
        assert!(d.contains(&(54_321.0, 9.0)));
        assert!(d.windows(2).all(|w| w[0].0 <= w[1].0));
        assert_eq!(downsample(&pts[..10], MAX_POINTS).len(), 10);
    }
}
