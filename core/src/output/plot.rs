//! Charts drawn once for both SVG and PNG, for every part of the project: the session plots of
//! the command line and the plugins' own (the exoskeleton's %MVC bars and trial panels). PNG
//! text uses DejaVu Sans from the `dejavu` crate, so no system font is needed.

use crate::error::{Error, Result};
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

/// Something drawable on any plotters backend (so that one drawing serves SVG and PNG).
pub trait Draw {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> std::result::Result<(), String>;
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
    crate::output::persist::write_durably_with(&named(".svg"), &mut |tmp| {
        let root = SVGBackend::new(tmp, size).into_drawing_area();
        chart.draw(&root).map_err(drawn)?;
        root.present().map_err(|e| drawn(e.to_string()))
    })?;
    crate::output::persist::write_durably_with(&named(".png"), &mut |tmp| {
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
