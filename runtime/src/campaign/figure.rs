//! A campaign's figure, `recovery.png`: one panel per recovery metric (frames to the first
//! reaction, frames back to formation, worst formation error, least separation), one column
//! per row of the table (fault kind and variant). Each applied fault is a dot; the column's
//! p50, p95 and max are bars (wide, middle, narrow) on a line from its min to its max. Text
//! uses DejaVu Sans embedded in the binary, as the recorder's figures do.

use super::table::{Metric, Row};
use plotters::prelude::*;
use plotters::style::FontStyle;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;
use std::sync::Once;

const FONT: &str = "sans-serif";
const WIDTH: u32 = 1400;
const PANEL_HEIGHT: u32 = 380;
const P50: RGBColor = RGBColor(31, 119, 180);
const P95: RGBColor = RGBColor(255, 127, 14);
const MAX: RGBColor = RGBColor(214, 39, 40);
const DOT: RGBColor = RGBColor(90, 90, 90);

static FONTS: Once = Once::new();

fn register_fonts() {
    FONTS.call_once(|| {
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
        let _ = plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold());
    });
}

/// One panel: its title and each row's values.
struct Panel<'a> {
    title: &'static str,
    unit: &'static str,
    metric: fn(&'a Row) -> &'a Metric,
    /// The column labels say how many faults never got back.
    never_back: bool,
}

/// Draws `rows` into `path` (PNG) under `title`; `variants` is the campaign's number of
/// variants (the columns name theirs when there are several).
pub fn draw(path: &Path, title: &str, rows: &[Row], variants: usize) -> Result<(), String> {
    register_fonts();
    let e = |x: &dyn std::fmt::Display| format!("drawing {}: {x}", path.display());
    let panels = [
        Panel {
            title: "frames to the first reaction",
            unit: "frames",
            metric: |r| &r.reaction_frames,
            never_back: false,
        },
        Panel {
            title: "frames back to formation (faults that got back)",
            unit: "frames",
            metric: |r| &r.formation_frames,
            never_back: true,
        },
        Panel {
            title: "worst formation error after the fault",
            unit: "m",
            metric: |r| &r.worst_error_m,
            never_back: false,
        },
        Panel {
            title: "least separation after the fault",
            unit: "m",
            metric: |r| &r.least_separation_m,
            never_back: false,
        },
    ];
    let height = PANEL_HEIGHT * panels.len() as u32 + 110;
    let base = BitMapBackend::new(path, (WIDTH, height)).into_drawing_area();
    base.fill(&WHITE).map_err(|x| e(&x))?;
    let (head, body) = base.split_vertically(110);
    head.draw(&Text::new(
        title.to_string(),
        (WIDTH as i32 / 2, 14),
        (FONT, 28)
            .into_font()
            .color(&BLACK)
            .pos(Pos::new(HPos::Center, VPos::Top)),
    ))
    .map_err(|x| e(&x))?;
    let legend = (FONT, 18).into_font().color(&BLACK);
    let mut x = 120;
    for (label, color, half) in [("p50", P50, 18), ("p95", P95, 13), ("max", MAX, 8)] {
        head.draw(&Rectangle::new(
            [(x + 20 - half, 74), (x + 20 + half, 78)],
            color.filled(),
        ))
        .map_err(|x| e(&x))?;
        head.draw(&Text::new(label, (x + 46, 66), legend.clone()))
            .map_err(|x| e(&x))?;
        x += 120;
    }
    head.draw(&Circle::new((x + 20, 76), 4, DOT.mix(0.6).filled()))
        .map_err(|x| e(&x))?;
    head.draw(&Text::new(
        "one applied fault (nearest-rank percentiles)",
        (x + 36, 66),
        legend.clone(),
    ))
    .map_err(|x| e(&x))?;
    let n = rows.len().max(1);
    let names: Vec<String> = rows.iter().map(|r| r.name(variants)).collect();
    for (panel, area) in panels.iter().zip(body.split_evenly((panels.len(), 1))) {
        let metrics: Vec<&Metric> = rows.iter().map(panel.metric).collect();
        let top = metrics
            .iter()
            .filter_map(|m| m.max())
            .fold(0.0_f64, f64::max);
        let y1 = if top > 0.0 { top * 1.12 } else { 1.0 };
        let mut chart = ChartBuilder::on(&area)
            .caption(panel.title, (FONT, 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(90)
            .build_cartesian_2d(-0.5..(n as f64 - 0.5), 0.0..y1)
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(2)
            .x_label_formatter(&|_| String::new())
            .y_desc(panel.unit)
            .axis_desc_style((FONT, 20))
            .label_style((FONT, 17))
            .light_line_style(BLACK.mix(0.06))
            .bold_line_style(BLACK.mix(0.15))
            .draw()
            .map_err(|x| e(&x))?;
        for (i, (m, name)) in metrics.iter().zip(&names).enumerate() {
            let c = i as f64;
            if let (Some(lo), Some(hi)) = (m.min(), m.max()) {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(c, lo), (c, hi)],
                        BLACK.mix(0.5).stroke_width(1),
                    )))
                    .map_err(|x| e(&x))?;
            }
            // Dots spread across the column, so that equal values stay visible.
            let k = m.values.len().max(1) as f64;
            chart
                .draw_series(m.values.iter().enumerate().map(|(j, v)| {
                    let dx = if k > 1.0 {
                        -0.2 + 0.4 * j as f64 / (k - 1.0)
                    } else {
                        0.0
                    };
                    Circle::new((c + dx, *v), 3, DOT.mix(0.5).filled())
                }))
                .map_err(|x| e(&x))?;
            for (v, color, half) in [
                (m.p50(), P50, 0.3),
                (m.p95(), P95, 0.22),
                (m.max(), MAX, 0.14),
            ] {
                if let Some(v) = v {
                    chart
                        .draw_series(std::iter::once(PathElement::new(
                            vec![(c - half, v), (c + half, v)],
                            color.stroke_width(3),
                        )))
                        .map_err(|x| e(&x))?;
                }
            }
            let (px, py) = chart.backend_coord(&(c, 0.0));
            let never = rows[i].never_back;
            let label = match (m.values.is_empty(), panel.never_back && never > 0) {
                (true, false) => format!("{name} (none)"),
                (true, true) => format!("{name} (none back, {never} never)"),
                (false, true) => format!("{name} ({never} never back)"),
                (false, false) => name.clone(),
            };
            base.draw(&Text::new(
                label,
                (px, py + 8),
                (FONT, 17)
                    .into_font()
                    .color(&BLACK)
                    .pos(Pos::new(HPos::Center, VPos::Top)),
            ))
            .map_err(|x| e(&x))?;
        }
    }
    base.present().map_err(|x| e(&x))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::table::{AppliedFault, Outcome, RunResult, rows};

    #[test]
    fn the_figure_is_a_png() {
        let f = |kind: &str, back: Option<f64>| AppliedFault {
            kind: kind.into(),
            first_reaction_frames: Some(3.0),
            frames_to_formation: back,
            worst_formation_error_m: Some(0.4),
            least_separation_m: Some(0.3),
            landed: 0,
        };
        let results: Vec<RunResult> = (0..5)
            .map(|i| RunResult {
                variant: 0,
                outcome: Outcome::Flown(vec![
                    f("kill brain", Some(300.0 + f64::from(i))),
                    f("untracked", None),
                ]),
            })
            .collect();
        let rows = rows(&results, &["base".into()]);
        let dir = std::env::temp_dir().join(format!("echelon-figure-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("recovery.png");
        draw(&path, "test: recovery", &rows, 1).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert!(bytes.len() > 1000);
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
