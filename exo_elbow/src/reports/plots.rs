//! Charts of a scenario, drawn once for both SVG and PNG: grouped %MVC bars like the paper's
//! Fig. 5/6, and per-trial plots of the arm, the pressure and the EMG of a strategy on a task.
//! PNG text uses DejaVu Sans from the `dejavu` crate, so no system font is needed.

use crate::reports::report::Results;
use crate::scenarios::experiment::TaskTest;
use mtpilco_core::{Error, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

pub const FONT: &str = "sans-serif";

/// One colour per method, in the paper's order (multi-task blue, then green and orange).
pub const COLORS: [RGBColor; 5] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(127, 127, 127),
    RGBColor(148, 103, 189),
];

fn plot_error(what: &Path, e: impl std::fmt::Display) -> Error {
    Error::Invalid { what: format!("plot {}", what.display()), reason: e.to_string() }
}

/// Registers the bundled font for the bitmap backend (once per process).
fn register_font() -> Result<()> {
    static DONE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok =
        *DONE.get_or_init(|| plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok());
    if ok {
        Ok(())
    } else {
        Err(Error::Invalid { what: "plot font".into(), reason: "DejaVu Sans did not load".into() })
    }
}

/// The charts this module draws.
pub enum Chart<'a> {
    /// The grouped %MVC bars of a scenario.
    MvcBars(&'a Results),
    /// The test repetitions of one strategy on one task, with a title.
    Trials(&'a str, &'a TaskTest),
}

/// Something drawable on any plotters backend (so that one drawing serves SVG and PNG).
pub trait Draw {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> std::result::Result<(), String>;
}

impl Draw for Chart<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> std::result::Result<(), String> {
        match self {
            Chart::MvcBars(r) => mvc_bars(root, r),
            Chart::Trials(title, test) => trial_panels(root, title, test),
        }
    }
}

/// Draws `chart` into `<stem>.svg` and `<stem>.png` of `size` pixels.
pub fn svg_and_png<C: Draw>(stem: &Path, size: (u32, u32), chart: &C) -> Result<()> {
    register_font()?;
    if let Some(dir) = stem.parent() {
        std::fs::create_dir_all(dir).map_err(|e| plot_error(stem, e))?;
    }
    // Appended, not `with_extension`: stems such as "multi-task--2.5_kg" contain dots.
    let named = |ext: &str| {
        let mut p = stem.as_os_str().to_owned();
        p.push(ext);
        std::path::PathBuf::from(p)
    };
    // Each file drawn beside its name and renamed when whole (a killed report leaves no
    // half-drawn chart).
    let drawn = |e: String| std::io::Error::other(e);
    mtpilco_core::persist::write_durably_with(&named(".svg"), &mut |tmp| {
        let root = SVGBackend::new(tmp, size).into_drawing_area();
        chart.draw(&root).map_err(drawn)?;
        root.present().map_err(|e| drawn(e.to_string()))
    })?;
    mtpilco_core::persist::write_durably_with(&named(".png"), &mut |tmp| {
        let root = BitMapBackend::new(tmp, size).into_drawing_area();
        chart.draw(&root).map_err(drawn)?;
        root.present().map_err(|e| drawn(e.to_string()))
    })
}

/// Draws the legend of a chart's labelled series.
pub fn legend<'a, DB, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    size: u32,
) -> std::result::Result<(), String>
where
    DB: DrawingBackend + 'a,
    CT: plotters::coord::CoordTranslate,
{
    chart
        .configure_series_labels()
        .position(position)
        .label_font((FONT, size))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())
}

/// The grouped %MVC bar chart of a scenario (biceps above, triceps below, ±1 sd whiskers).
pub fn mvc_bars<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, r: &Results) -> std::result::Result<(), String> {
    let s = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(s)?;
    let Some(first) = r.methods.first() else { return Ok(()) };
    let tasks: Vec<String> =
        first.tasks.iter().map(|t| format!("{}{}", t.name, if t.training { " (train)" } else { "" })).collect();
    let n_tasks = tasks.len() as f64;
    let n_methods = r.methods.len() as f64;
    let top = r
        .methods
        .iter()
        .flat_map(|m| {
            m.tasks.iter().flat_map(|t| [t.biceps_mvc.mean + t.biceps_mvc.sd, t.triceps_mvc.mean + t.triceps_mvc.sd])
        })
        .fold(1.0, f64::max)
        * 1.15;
    let panels = root.split_evenly((2, 1));
    for (panel, muscle) in panels.iter().zip(["biceps", "triceps"]) {
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{} — {muscle} %MVC (mean ± sd)", r.scenario), (FONT, 18))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(45)
            .build_cartesian_2d(0.0..n_tasks, 0.0..top)
            .map_err(s)?;
        let names = tasks.clone();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(2 * tasks.len() + 1)
            .x_label_formatter(&move |x| {
                let i = x.floor();
                if (x - i - 0.5).abs() < 1e-6 && (i as usize) < names.len() {
                    names[i as usize].clone()
                } else {
                    String::new()
                }
            })
            .y_desc("%MVC")
            .label_style((FONT, 13))
            .draw()
            .map_err(s)?;
        for (mi, m) in r.methods.iter().enumerate() {
            let color = COLORS[mi % COLORS.len()];
            let width = 0.8 / n_methods;
            let bars: Vec<(f64, f64, f64)> = m
                .tasks
                .iter()
                .enumerate()
                .map(|(ti, t)| {
                    let st = if muscle == "biceps" { t.biceps_mvc } else { t.triceps_mvc };
                    (ti as f64 + 0.1 + mi as f64 * width, st.mean, st.sd)
                })
                .collect();
            chart
                .draw_series(
                    bars.iter().map(|&(x, mean, _)| {
                        Rectangle::new([(x, 0.0), (x + 0.9 * width, mean.max(0.0))], color.filled())
                    }),
                )
                .map_err(s)?
                .label(m.name.clone())
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], color.filled()));
            chart
                .draw_series(bars.iter().map(|&(x, mean, sd)| {
                    let c = x + 0.45 * width;
                    PathElement::new(vec![(c, (mean - sd).max(0.0)), (c, mean + sd)], BLACK)
                }))
                .map_err(s)?;
        }
        legend(&mut chart, SeriesLabelPosition::UpperLeft, 13)?;
    }
    Ok(())
}

/// The test repetitions of one strategy on one task: joint angle against the reference, the
/// PAM pressure, and the biceps/triceps envelopes, over the trial.
pub fn trial_panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    test: &TaskTest,
) -> std::result::Result<(), String> {
    let s = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(s)?;
    let t_end = test.logs.iter().flat_map(|l| l.t.last().copied()).fold(0.2, f64::max);
    let panels = root.split_evenly((3, 1));
    type Series<'a> = Vec<(&'a str, RGBColor, Box<dyn Fn(&crate::user::sim::TrialLog) -> Vec<f64> + 'a>)>;
    let rows: [(&str, &str, Series); 3] = [
        (
            "joint angle",
            "rad",
            vec![
                ("q", COLORS[0], Box::new(|l: &crate::user::sim::TrialLog| l.q.clone())),
                ("reference", BLACK, Box::new(|l: &crate::user::sim::TrialLog| l.q_ref.clone())),
            ],
        ),
        (
            "PAM pressure",
            "MPa",
            vec![("pressure", COLORS[2], Box::new(|l: &crate::user::sim::TrialLog| l.pressure.clone()))],
        ),
        (
            "EMG envelope",
            "%MVC",
            vec![
                (
                    "biceps",
                    COLORS[1],
                    Box::new(|l: &crate::user::sim::TrialLog| l.biceps.iter().map(|v| 100.0 * v).collect()),
                ),
                (
                    "triceps",
                    COLORS[4],
                    Box::new(|l: &crate::user::sim::TrialLog| l.triceps.iter().map(|v| 100.0 * v).collect()),
                ),
            ],
        ),
    ];
    for (k, (panel, (name, unit, series))) in panels.iter().zip(rows).enumerate() {
        let values: Vec<f64> = test.logs.iter().flat_map(|l| series.iter().flat_map(move |(_, _, f)| f(l))).collect();
        let lo = values.iter().cloned().fold(0.0, f64::min);
        let hi = values.iter().cloned().fold(1e-3, f64::max) * 1.1;
        let caption = if k == 0 { format!("{title} — {name}") } else { name.to_string() };
        let mut chart = ChartBuilder::on(panel)
            .caption(caption, (FONT, 16))
            .margin(8)
            .x_label_area_size(25)
            .y_label_area_size(45)
            .build_cartesian_2d(0.0..t_end, lo..hi)
            .map_err(s)?;
        chart.configure_mesh().x_desc("t (s)").y_desc(unit).label_style((FONT, 12)).draw().map_err(s)?;
        for (label, color, f) in &series {
            for (i, log) in test.logs.iter().enumerate() {
                let ys = f(log);
                let line = chart
                    .draw_series(LineSeries::new(log.t.iter().cloned().zip(ys), color.stroke_width(1)))
                    .map_err(s)?;
                if i == 0 {
                    let c = *color;
                    line.label(*label).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], c));
                }
            }
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight, 12)?;
    }
    Ok(())
}
