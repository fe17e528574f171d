//! Plots of a generic learning session: the cost per iteration, and the predicted state
//! distribution (mean ± 2σ) of the last policy against its real trial.

use crate::core::learn::experiment::IterationLog;
use crate::core::output::plot::{COLORS, Draw, FONT, legend};
use crate::core::rollout::objective::Prediction;
use crate::core::system::Trajectory;
use plotters::coord::Shift;
use plotters::prelude::*;

/// Real cost of each iteration's trial(s) and the predicted cost of its policy, at the
/// iteration's number as the CLI's progress and `iterations.jsonl` give it (from 0).
pub struct CostChart<'a>(pub &'a [IterationLog]);

impl Draw for CostChart<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let s = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        root.fill(&WHITE).map_err(s)?;
        let logs = self.0;
        let real: Vec<(f64, f64)> = logs
            .iter()
            .map(|l| (l.iteration as f64, l.trial_costs.iter().sum::<f64>() / l.trial_costs.len().max(1) as f64))
            .collect();
        // An iteration whose optimization could not start has no prediction (NaN).
        let predicted: Vec<(f64, f64)> = logs
            .iter()
            .filter(|l| l.predicted_cost.is_finite())
            .map(|l| (l.iteration as f64, l.predicted_cost))
            .collect();
        let top = real.iter().chain(&predicted).map(|p| p.1).fold(1e-3, f64::max) * 1.1;
        let last = logs.iter().map(|l| l.iteration as f64).fold(0.0, f64::max);
        let mut chart = ChartBuilder::on(root)
            .caption("cost per iteration", (FONT, 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(-0.5..(last + 0.5), 0.0..top)
            .map_err(s)?;
        chart
            .configure_mesh()
            .x_labels(logs.len().min(20))
            // Iterations are whole numbers: a tick between two is left unlabelled.
            .x_label_formatter(&|x| if x.fract().abs() < 1e-9 { format!("{x:.0}") } else { String::new() })
            .x_desc("iteration")
            .y_desc("long-term cost")
            .label_style((FONT, 13))
            .draw()
            .map_err(s)?;
        for (label, points, color) in
            [("real trial (mean over tasks)", &real, COLORS[0]), ("predicted", &predicted, COLORS[2])]
        {
            chart
                .draw_series(LineSeries::new(points.iter().cloned(), color.stroke_width(2)))
                .map_err(s)?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], color));
            chart.draw_series(points.iter().map(|p| Circle::new(*p, 3, color.filled()))).map_err(s)?;
        }
        legend(&mut chart, SeriesLabelPosition::UpperRight, 13)?;
        Ok(())
    }
}

/// One panel per state dimension: predicted mean ± 2σ over the horizon and the real trial.
pub struct PredictionChart<'a> {
    pub title: String,
    pub prediction: &'a Prediction,
    pub trial: &'a Trajectory,
}

impl Draw for PredictionChart<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let s = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        root.fill(&WHITE).map_err(s)?;
        let d = self.trial.states[0].len();
        let dt = self.trial.dt;
        let panels = root.split_evenly((d, 1));
        for (k, panel) in panels.iter().enumerate() {
            let mean: Vec<(f64, f64)> =
                self.prediction.means.iter().enumerate().map(|(t, m)| ((t + 1) as f64 * dt, m[k])).collect();
            let band: Vec<(f64, f64, f64)> = self
                .prediction
                .means
                .iter()
                .zip(&self.prediction.covs)
                .enumerate()
                .map(|(t, (m, c))| ((t + 1) as f64 * dt, m[k] - 2.0 * c[(k, k)].sqrt(), m[k] + 2.0 * c[(k, k)].sqrt()))
                .collect();
            let real: Vec<(f64, f64)> =
                self.trial.states.iter().enumerate().map(|(t, x)| (t as f64 * dt, x[k])).collect();
            let lo = band.iter().map(|b| b.1).chain(real.iter().map(|r| r.1)).fold(f64::INFINITY, f64::min);
            let hi = band.iter().map(|b| b.2).chain(real.iter().map(|r| r.1)).fold(f64::NEG_INFINITY, f64::max);
            let pad = ((hi - lo) * 0.05).max(1e-6);
            let t_end = (self.prediction.means.len().max(self.trial.states.len() - 1)) as f64 * dt;
            let caption = if k == 0 { format!("{} — state {k}", self.title) } else { format!("state {k}") };
            let mut chart = ChartBuilder::on(panel)
                .caption(caption, (FONT, 14))
                .margin(6)
                .x_label_area_size(22)
                .y_label_area_size(50)
                .build_cartesian_2d(0.0..t_end, (lo - pad)..(hi + pad))
                .map_err(s)?;
            chart.configure_mesh().label_style((FONT, 11)).draw().map_err(s)?;
            let fill = COLORS[2].mix(0.25);
            let polygon: Vec<(f64, f64)> =
                band.iter().map(|b| (b.0, b.2)).chain(band.iter().rev().map(|b| (b.0, b.1))).collect();
            chart
                .draw_series(std::iter::once(Polygon::new(polygon, fill.filled())))
                .map_err(s)?
                .label("predicted ± 2σ")
                .legend(move |(x, y)| Rectangle::new([(x, y - 4), (x + 14, y + 4)], fill.filled()));
            chart.draw_series(LineSeries::new(mean, COLORS[2].stroke_width(2))).map_err(s)?;
            chart
                .draw_series(LineSeries::new(real, COLORS[0].stroke_width(2)))
                .map_err(s)?
                .label("real trial")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], COLORS[0]));
            if k == 0 {
                legend(&mut chart, SeriesLabelPosition::UpperRight, 11)?;
            }
        }
        Ok(())
    }
}
