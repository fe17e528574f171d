//! Charts of a scenario (drawn through `mtpilco_core::output::plot`): grouped %MVC bars like the
//! paper's Fig. 5/6 with the EMG cost beneath, and per-trial plots of the arm, the pressure and the EMG of a strategy on
//! a task.

use crate::scenarios::experiment::TaskTest;
use crate::scenarios::results::{Results, TaskResult};
use mtpilco_core::output::plot::{COLORS, Draw, FONT, legend};
use plotters::coord::Shift;
use plotters::prelude::*;

/// A whisker of the %MVC bars: (method, task, muscle 0 biceps / 1 triceps) → (low, high).
pub type Whisker<'a> = dyn Fn(&str, &str, usize) -> (f64, f64) + 'a;

/// The charts this module draws.
pub enum Chart<'a> {
    /// The grouped %MVC bars of a scenario (whiskers ±1 sd) and its EMG costs.
    MvcBars(&'a Results),
    /// Means over subjects as grouped %MVC bars, with the whiskers given and what they are.
    MvcMeans(&'a Results, &'a Whisker<'a>, &'a str),
    /// The test repetitions of one strategy on one task, with a title.
    Trials(&'a str, &'a TaskTest),
}

impl Draw for Chart<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> std::result::Result<(), String> {
        match self {
            Chart::MvcBars(r) => {
                let sd = |m: &str, t: &str, muscle: usize| {
                    let st = r.methods.iter().find(|x| x.name == m).and_then(|x| x.tasks.iter().find(|x| x.name == t));
                    st.map_or((f64::NAN, f64::NAN), |t| {
                        let st = if muscle == 0 { t.biceps_mvc } else { t.triceps_mvc };
                        (st.mean - st.sd, st.mean + st.sd)
                    })
                };
                mvc_bars(root, r, &sd, "mean ± sd")
            }
            Chart::MvcMeans(r, whisker, what) => mvc_bars(root, r, whisker, what),
            Chart::Trials(title, test) => trial_panels(root, title, test),
        }
    }
}

/// The grouped bar charts of a scenario: biceps %MVC, triceps %MVC (with `whisker`'s range on
/// each bar, named `what` in the captions) and the EMG cost the strategies minimized. Tasks no
/// learned strategy trained on are starred, as in the table.
pub fn mvc_bars<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    r: &Results,
    whisker: &Whisker<'_>,
    what: &str,
) -> std::result::Result<(), String> {
    let s = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(s)?;
    let Some(first) = r.methods.first() else { return Ok(()) };
    let tasks: Vec<String> = first
        .tasks
        .iter()
        .enumerate()
        .map(|(i, t)| {
            let trained = r.methods.iter().any(|m| m.tasks.get(i).is_some_and(|t| t.training));
            format!("{}{}", t.name, if trained { " (train)" } else { "*" })
        })
        .collect();
    let mvc_top = r
        .methods
        .iter()
        .flat_map(|m| {
            m.tasks.iter().flat_map(|t| {
                [
                    t.biceps_mvc.mean.max(whisker(&m.name, &t.name, 0).1),
                    t.triceps_mvc.mean.max(whisker(&m.name, &t.name, 1).1),
                ]
            })
        })
        .filter(|v| v.is_finite())
        .fold(1.0, f64::max)
        * 1.15;
    let cost_top = r
        .methods
        .iter()
        .flat_map(|m| m.tasks.iter().map(|t| t.mean_cost))
        .filter(|v| v.is_finite())
        .fold(1e-3, f64::max)
        * 1.15;
    let no_whisker = |_: &str, _: &str| (f64::NAN, f64::NAN);
    let panels = root.split_evenly((3, 1));
    let rows: [BarPanel; 3] = [
        (
            format!("{} — biceps %MVC ({what}); * unseen", r.scenario),
            "%MVC",
            mvc_top,
            Box::new(|t| t.biceps_mvc.mean),
            Box::new(|m, t| whisker(m, t, 0)),
        ),
        (
            format!("{} — triceps %MVC ({what})", r.scenario),
            "%MVC",
            mvc_top,
            Box::new(|t| t.triceps_mvc.mean),
            Box::new(|m, t| whisker(m, t, 1)),
        ),
        (
            format!("{} — EMG cost per repetition, the quantity minimized", r.scenario),
            "cost",
            cost_top,
            Box::new(|t| t.mean_cost),
            Box::new(no_whisker),
        ),
    ];
    for (panel, (caption, unit, top, value, whisker)) in panels.iter().zip(rows) {
        bar_panel(panel, r, &tasks, (&caption, unit, top), value.as_ref(), whisker.as_ref())?;
    }
    Ok(())
}

/// A panel of the bar chart: its caption, y axis name and top, each bar's value and whisker.
type BarPanel<'a> =
    (String, &'static str, f64, Box<dyn Fn(&TaskResult) -> f64>, Box<dyn Fn(&str, &str) -> (f64, f64) + 'a>);

/// One panel of grouped bars: per task, one bar per method of `value`, with `whisker`'s range.
fn bar_panel<DB: DrawingBackend>(
    panel: &DrawingArea<DB, Shift>,
    r: &Results,
    tasks: &[String],
    (caption, unit, top): (&str, &str, f64),
    value: &dyn Fn(&TaskResult) -> f64,
    whisker: &dyn Fn(&str, &str) -> (f64, f64),
) -> std::result::Result<(), String> {
    let s = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let n_methods = r.methods.len() as f64;
    let mut chart = ChartBuilder::on(panel)
        .caption(caption, (FONT, 17))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..tasks.len() as f64, 0.0..top)
        .map_err(s)?;
    let names = tasks.to_vec();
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
        .y_desc(unit)
        .label_style((FONT, 13))
        .draw()
        .map_err(s)?;
    for (mi, m) in r.methods.iter().enumerate() {
        let color = COLORS[mi % COLORS.len()];
        let width = 0.8 / n_methods;
        let bars: Vec<(f64, f64, (f64, f64))> = m
            .tasks
            .iter()
            .enumerate()
            .map(|(ti, t)| (ti as f64 + 0.1 + mi as f64 * width, value(t), whisker(&m.name, &t.name)))
            .collect();
        chart
            .draw_series(
                bars.iter()
                    .map(|&(x, mean, _)| Rectangle::new([(x, 0.0), (x + 0.9 * width, mean.max(0.0))], color.filled())),
            )
            .map_err(s)?
            .label(m.name.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], color.filled()));
        chart
            .draw_series(bars.iter().filter(|b| b.2.0.is_finite() && b.2.1.is_finite()).map(|&(x, _, (lo, hi))| {
                let c = x + 0.45 * width;
                PathElement::new(vec![(c, lo.max(0.0)), (c, hi)], BLACK)
            }))
            .map_err(s)?;
    }
    legend(&mut chart, SeriesLabelPosition::UpperLeft, 13)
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
    type Series<'a> = Vec<(&'a str, RGBColor, Box<dyn Fn(&crate::user::plant::TrialLog) -> Vec<f64> + 'a>)>;
    let rows: [(&str, &str, Series); 3] = [
        (
            "joint angle",
            "rad",
            vec![
                ("q", COLORS[0], Box::new(|l: &crate::user::plant::TrialLog| l.q.clone())),
                ("reference", BLACK, Box::new(|l: &crate::user::plant::TrialLog| l.q_ref.clone())),
            ],
        ),
        (
            "PAM pressure",
            "MPa",
            vec![("pressure", COLORS[2], Box::new(|l: &crate::user::plant::TrialLog| l.pressure.clone()))],
        ),
        (
            "EMG envelope",
            "%MVC",
            vec![
                (
                    "biceps",
                    COLORS[1],
                    Box::new(|l: &crate::user::plant::TrialLog| l.biceps.iter().map(|v| 100.0 * v).collect()),
                ),
                (
                    "triceps",
                    COLORS[4],
                    Box::new(|l: &crate::user::plant::TrialLog| l.triceps.iter().map(|v| 100.0 * v).collect()),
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
            // Room for the tick labels and, below them, the axis name.
            .x_label_area_size(38)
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
