//! The paper's figures from a recording, as PNG files (Sections 3.3 and 4.1, Figs. 7-15).
//!
//! | file | what | paper |
//! | --- | --- | --- |
//! | `xy_paths.png` | x-y paths: leader, virtual followers (generated), followers; ▲ start, ■ end | Figs. 7, 12 |
//! | `height.png` | height -z against time, same lines | Figs. 7, 12 (z plot) |
//! | `generator_errors.png` | e1 (x, y in the virtual vehicle's frame) and e_z against time | Figs. 8, 15 |
//! | `tracking_errors.png` | ‖p - p_ref‖ of each follower against time | Figs. 9, 14 |
//! | `velocities.png` | followers' velocity (NED) and their references against time | Fig. 13 |
//! | `distances.png` | distance leader-follower and between followers against time | Fig. 10 |
//! | `recovery.png` | each follower's formation error as the recovery metrics take it, the bound `formation.recovered_within_m` (only for a recording with faults) | [`echelon_core::recovery`] |
//!
//! Every figure against time marks every fault of the recording (`<swarm>/faults/fault`): a
//! vertical line where it was applied, a shaded span to its end (thawed, restarted, over) and
//! a short label (`#0 f1/brain kill`).
//!
//! One vehicle, one colour in every figure; virtual followers and references are dashed in
//! their follower's colour. Text uses DejaVu Sans embedded in the binary, so no system font is
//! needed. Positions are NED (x north, y east, z down): heights are plotted as -z.

use std::path::{Path, PathBuf};
use std::sync::Once;

use echelon_core::recovery::pair_occurrences;
use echelon_messages::Reference;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::error::RecordingError;
use crate::frames::{Frames, formation_pairs};
use crate::reader::Recording;

/// Figure size, pixels.
const WIDTH: u32 = 1400;
/// Height of a one-panel figure, pixels.
const HEIGHT: u32 = 900;
/// Height of each panel of a stacked figure, pixels.
const PANEL_HEIGHT: u32 = 420;
/// The font family name the figures register and use.
const FONT: &str = "sans-serif";

static FONTS: Once = Once::new();

/// Registers the embedded DejaVu Sans with plotters (once per process).
fn register_fonts() {
    FONTS.call_once(|| {
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
        let _ = plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold());
        let _ = plotters::style::register_font(FONT, FontStyle::Italic, dejavu::sans::oblique());
    });
}

/// Vehicle colours: leader first (black), then well-separated hues.
const PALETTE: [RGBColor; 10] = [
    RGBColor(0, 0, 0),
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
    RGBColor(188, 189, 34),
];

/// Colours of follower-follower pairs in the distance figure (not vehicles).
const PAIR_PALETTE: [RGBColor; 4] = [
    RGBColor(110, 110, 110),
    RGBColor(160, 120, 40),
    RGBColor(90, 140, 140),
    RGBColor(150, 90, 130),
];

/// The colour of vehicle `index` (in [`Recording::vehicle_order`]).
pub fn vehicle_color(index: usize) -> RGBColor {
    PALETTE[index % PALETTE.len()]
}

/// The colour of fault marks.
const FAULT_COLOR: RGBColor = RGBColor(170, 0, 90);

/// A fault on the time axis (module doc).
#[derive(Debug, Clone, PartialEq)]
struct FaultMark {
    /// Sim time at which it was applied, s.
    applied_s: f64,
    /// Sim time of its end, s, if it has one.
    end_s: Option<f64>,
    /// `#0 f1/brain kill`.
    label: String,
}

/// The faults of `rec`, paired with their ends.
fn fault_marks(rec: &Recording) -> Vec<FaultMark> {
    pair_occurrences(&rec.fault_occurrences())
        .into_iter()
        .map(|span| {
            let a = &span.applied;
            FaultMark {
                applied_s: a.time_s,
                end_s: span.end.map(|e| e.time_s),
                label: match a.index {
                    Some(i) => format!("#{i} {} {}", a.target, a.action),
                    None => format!("{} {}", a.target, a.action),
                },
            }
        })
        .collect()
}

/// The legend's note on fault marks.
const FAULT_NOTE: &str = "faults: line when applied, shaded to their end";

/// One line of a figure.
struct Line {
    label: String,
    color: RGBColor,
    dashed: bool,
    width: u32,
    points: Vec<(f64, f64)>,
}

impl Line {
    fn solid(label: impl Into<String>, color: RGBColor, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            color,
            dashed: false,
            width: 2,
            points,
        }
    }
    fn dashed(label: impl Into<String>, color: RGBColor, points: Vec<(f64, f64)>) -> Self {
        Self {
            dashed: true,
            ..Self::solid(label, color, points)
        }
    }
}

/// A panel of a stacked time figure.
struct Panel {
    title: String,
    y_label: String,
    lines: Vec<Line>,
    /// The quantity is never negative: the axis starts at 0.
    non_negative: bool,
}

fn plot_err(path: &Path, e: impl std::fmt::Display) -> RecordingError {
    RecordingError::Plot {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

/// `(min, max)` of an iterator, widened so that it is never empty, with a margin.
fn padded_range(values: impl Iterator<Item = f64>, margin: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let span = (hi - lo).max(0.05);
    let mid = 0.5 * (lo + hi);
    let half = 0.5 * span * (1.0 + 2.0 * margin);
    (mid - half, mid + half)
}

/// The brush offsets, in pixels, that give a line of `width` pixels: thick lines are drawn as
/// several 1-pixel polylines, because plotters' wide strokes use miter joins that shoot far
/// out of the chart on noisy data (sharp reversals every sample).
fn brush(width: u32) -> Vec<(i32, i32)> {
    let r = (width.max(1) as i32 - 1) / 2;
    let mut out = vec![(0, 0)];
    for d in 1..=r {
        out.extend([(d, 0), (-d, 0), (0, d), (0, -d)]);
    }
    if width >= 2 && width.is_multiple_of(2) {
        out.extend([(1, 0), (0, 1)]);
    }
    out.sort_unstable();
    out.dedup();
    out
}

/// Draws `lines` on `chart`; `px` is the size of one pixel in data units (x, y).
fn draw_lines<'a, DB: DrawingBackend + 'a, CT>(
    chart: &mut ChartContext<'a, DB, CT>,
    lines: &[Line],
    px: (f64, f64),
    path: &Path,
) -> Result<(), RecordingError>
where
    CT: plotters::coord::CoordTranslate<From = (f64, f64)>,
{
    for line in lines {
        if line.points.is_empty() {
            continue;
        }
        let style = line.color.stroke_width(1);
        for (ox, oy) in brush(line.width) {
            let (dx, dy) = (f64::from(ox) * px.0, f64::from(oy) * px.1);
            let pts = line.points.iter().map(move |(x, y)| (x + dx, y + dy));
            if line.dashed {
                chart
                    .draw_series(DashedLineSeries::new(pts, 10, 6, style))
                    .map_err(|e| plot_err(path, e))?;
            } else {
                chart
                    .draw_series(LineSeries::new(pts, style))
                    .map_err(|e| plot_err(path, e))?;
            }
        }
    }
    Ok(())
}

/// One pixel of `chart`'s plotting area in data units, for the data ranges given.
fn pixel_size<'a, DB: DrawingBackend + 'a, CT>(
    chart: &ChartContext<'a, DB, CT>,
    x: (f64, f64),
    y: (f64, f64),
) -> (f64, f64)
where
    CT: plotters::coord::CoordTranslate<From = (f64, f64)>,
{
    let (xr, yr) = chart.plotting_area().get_pixel_range();
    let w = f64::from((xr.end - xr.start).max(1));
    let h = f64::from((yr.end - yr.start).max(1));
    ((x.1 - x.0) / w, (y.1 - y.0) / h)
}

/// Legend text size, pixels.
const LEGEND_FONT: u32 = 18;

/// Width a legend for `labels` needs, pixels.
fn legend_width<'a>(labels: impl Iterator<Item = &'a str>) -> u32 {
    let longest = labels.map(|l| l.chars().count()).max().unwrap_or(0) as u32;
    (longest * LEGEND_FONT * 45 / 100 + 70).clamp(160, 560)
}

/// Draws a legend of `lines` (plus `extra` text lines) at the top of `area`, outside the chart.
fn draw_side_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    lines: &[Line],
    extra: &[&str],
    path: &Path,
) -> Result<(), RecordingError> {
    let font = (FONT, LEGEND_FONT).into_font().color(&BLACK);
    let mut y = 60;
    for line in lines.iter().filter(|l| !l.points.is_empty()) {
        let s = line.color.stroke_width(line.width.max(3));
        let segments: Vec<(i32, i32)> = if line.dashed {
            vec![(8, 18), (26, 36)]
        } else {
            vec![(8, 36)]
        };
        for (a, b) in segments {
            area.draw(&PathElement::new(vec![(a, y), (b, y)], s))
                .map_err(|e| plot_err(path, e))?;
        }
        area.draw(&Text::new(line.label.clone(), (46, y - 10), font.clone()))
            .map_err(|e| plot_err(path, e))?;
        y += 28;
    }
    for text in extra {
        area.draw(&Text::new(text.to_string(), (8, y - 10), font.clone()))
            .map_err(|e| plot_err(path, e))?;
        y += 28;
    }
    Ok(())
}

/// Tick labels with as many decimals as the axis span needs, and no "-0.0".
fn tick_label(v: f64, span: f64) -> String {
    let decimals = (1.0 - span.max(1e-9).log10().floor()).clamp(0.0, 5.0) as usize;
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s.trim_start_matches('-').to_string()
    } else {
        s
    }
}

/// A figure's root area, white, with its title.
fn titled_root<'a>(
    path: &'a Path,
    size: (u32, u32),
    title: &str,
) -> Result<DrawingArea<BitMapBackend<'a>, Shift>, RecordingError> {
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
    let root = root.margin(10, 0, 0, 0);
    root.titled(title, (FONT, 30).into_font())
        .map_err(|e| plot_err(path, e))
}

/// A figure of `panels` stacked vertically, sharing the time axis `[0, t_end]`, with the
/// faults `marks` on it.
fn time_figure(
    path: &Path,
    title: &str,
    t_end: f64,
    marks: &[FaultMark],
    panels: &[Panel],
) -> Result<(), RecordingError> {
    let height = HEIGHT.max(PANEL_HEIGHT * panels.len() as u32 + 80);
    let root = titled_root(path, (WIDTH, height), title)?;
    let extra: &[&str] = if marks.is_empty() { &[] } else { &[FAULT_NOTE] };
    let legend_w = legend_width(
        panels
            .iter()
            .flat_map(|p| p.lines.iter().map(|l| l.label.as_str()))
            .chain(extra.iter().copied()),
    );
    let (charts, legends) = root.split_horizontally(WIDTH - legend_w);
    let areas = charts.split_evenly((panels.len(), 1));
    let legend_areas = legends.split_evenly((panels.len(), 1));
    for ((panel, area), legend) in panels.iter().zip(&areas).zip(&legend_areas) {
        time_panel(area, panel, t_end, marks, path)?;
        draw_side_legend(legend, &panel.lines, extra, path)?;
    }
    root.present().map_err(|e| plot_err(path, e))
}

fn time_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    t_end: f64,
    marks: &[FaultMark],
    path: &Path,
) -> Result<(), RecordingError> {
    let (mut y0, y1) = padded_range(
        panel
            .lines
            .iter()
            .flat_map(|l| l.points.iter().map(|p| p.1)),
        0.08,
    );
    if panel.non_negative {
        y0 = 0.0;
    }
    let span = y1 - y0;
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, (FONT, 22))
        .margin(12)
        .x_label_area_size(50)
        .y_label_area_size(90)
        .build_cartesian_2d(0.0..t_end.max(0.1), y0..y1)
        .map_err(|e| plot_err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("time t [s]")
        .y_desc(panel.y_label.as_str())
        .y_label_formatter(&|v| tick_label(*v, span))
        .x_label_formatter(&|v| tick_label(*v, t_end.max(0.1)))
        .axis_desc_style((FONT, 20))
        .label_style((FONT, 17))
        .light_line_style(BLACK.mix(0.06))
        .bold_line_style(BLACK.mix(0.15))
        .draw()
        .map_err(|e| plot_err(path, e))?;
    let x1 = t_end.max(0.1);
    let px = pixel_size(&chart, (0.0, x1), (y0, y1));
    // Spans under the lines, the fault lines and labels over them.
    for m in marks {
        if let Some(end) = m.end_s.filter(|e| *e > m.applied_s) {
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(m.applied_s.clamp(0.0, x1), y0), (end.clamp(0.0, x1), y1)],
                    FAULT_COLOR.mix(0.10).filled(),
                )))
                .map_err(|e| plot_err(path, e))?;
        }
    }
    draw_lines(&mut chart, &panel.lines, px, path)?;
    let font = (FONT, 15).into_font().color(&FAULT_COLOR);
    for (i, m) in marks.iter().enumerate() {
        let t = m.applied_s.clamp(0.0, x1);
        for dx in [0.0, px.0] {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(t + dx, y0), (t + dx, y1)],
                    FAULT_COLOR.stroke_width(1),
                )))
                .map_err(|e| plot_err(path, e))?;
        }
        // Staggered, so that labels of faults close in time stay readable.
        let dy = 4 + 18 * (i % 4) as i32;
        chart
            .draw_series(std::iter::once(
                EmptyElement::at((t, y1)) + Text::new(m.label.clone(), (5, dy), font.clone()),
            ))
            .map_err(|e| plot_err(path, e))?;
    }
    Ok(())
}

/// The roles the figures need.
struct Cast {
    frames: Frames,
    /// Indices of followers (vehicles with a leader).
    followers: Vec<usize>,
    /// Indices of vehicles without a leader.
    leaders: Vec<usize>,
    t_end: f64,
    /// The recording's faults.
    marks: Vec<FaultMark>,
}

impl Cast {
    fn new(rec: &Recording) -> Self {
        let frames = Frames::new(rec);
        let (mut followers, mut leaders) = (Vec::new(), Vec::new());
        for (i, n) in frames.names.iter().enumerate() {
            let has_leader = rec.leader_of(n).is_some() || rec.vehicles[n].is_follower();
            if has_leader {
                followers.push(i);
            } else {
                leaders.push(i);
            }
        }
        let t_end = frames.times.values().copied().fold(0.0, f64::max);
        Self {
            frames,
            followers,
            leaders,
            t_end,
            marks: fault_marks(rec),
        }
    }
    fn name(&self, i: usize) -> &str {
        &self.frames.names[i]
    }
    /// A follower's references once its virtual vehicle is initialised.
    fn references(&self, i: usize) -> impl Iterator<Item = &Reference> {
        self.frames.vehicles[i].reference.values()
    }
    /// Line width of follower `i`: the first followers drawn wider, so that followers whose
    /// curves coincide (e.g. the same e1 or height) all stay visible.
    fn width(&self, i: usize) -> u32 {
        let n = self.followers.len();
        match self.followers.iter().position(|&f| f == i) {
            Some(j) if n > 1 => 2 + ((3 * (n - 1 - j)) as f64 / (n - 1) as f64).round() as u32,
            _ => 2,
        }
    }
    /// True while a follower's generator runs (the paper plots errors only then).
    fn generator_running(&self) -> bool {
        self.followers
            .iter()
            .any(|&i| self.references(i).any(|r| r.generator_is_on()))
    }
}

/// Draws every figure the recording has data for into `out_dir` (created if needed) and
/// returns their paths. Fails when the recording has no vehicle at all.
pub fn plot(rec: &Recording, out_dir: &Path) -> Result<Vec<PathBuf>, RecordingError> {
    register_fonts();
    std::fs::create_dir_all(out_dir).map_err(|source| RecordingError::Io {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let cast = Cast::new(rec);
    if cast.frames.names.is_empty() {
        return Err(RecordingError::Empty(format!(
            "{}: no vehicle topics to plot",
            rec.path.display()
        )));
    }
    let scenario = rec.scenario.as_ref().map_or_else(
        || "recording".to_string(),
        |s| format!("scenario {}", s.name),
    );
    let mut out = Vec::new();

    let p = out_dir.join("xy_paths.png");
    xy_figure(&cast, &p, &format!("Paths in the x-y plane ({scenario})"))?;
    out.push(p);

    let p = out_dir.join("height.png");
    height_figure(&cast, &p, &format!("Height against time ({scenario})"))?;
    out.push(p);

    if !cast.followers.is_empty() {
        let p = out_dir.join("generator_errors.png");
        generator_figure(
            &cast,
            &p,
            &format!("Trajectory generator errors of the virtual followers ({scenario})"),
        )?;
        out.push(p);

        let p = out_dir.join("tracking_errors.png");
        tracking_figure(
            &cast,
            &p,
            &format!("Trajectory tracking errors of the followers ({scenario})"),
        )?;
        out.push(p);

        let p = out_dir.join("velocities.png");
        velocity_figure(
            &cast,
            &p,
            &format!("Velocities of the followers, NED ({scenario})"),
        )?;
        out.push(p);

        let pairs = formation_pairs(rec, &cast.frames);
        if !pairs.is_empty() {
            let p = out_dir.join("distances.png");
            distance_figure(
                &cast,
                &pairs,
                &p,
                &format!("Distances between vehicles ({scenario})"),
            )?;
            out.push(p);
        }

        if !rec.faults.is_empty() {
            let p = out_dir.join("recovery.png");
            recovery_figure(
                rec,
                &cast,
                &p,
                &format!("Formation errors and faults ({scenario})"),
            )?;
            out.push(p);
        }
    }
    Ok(out)
}

/// Each follower's formation error as the recovery metrics take it ([`echelon_core::recovery`]:
/// the true error against its leader, or its brain's own after a hand-over), with the bound
/// within which the formation counts as back.
fn recovery_figure(
    rec: &Recording,
    cast: &Cast,
    path: &Path,
    title: &str,
) -> Result<(), RecordingError> {
    let mut series: Vec<Vec<(f64, f64)>> = Vec::new();
    let fed = crate::report::summarise(rec, &cast.frames, |t, b| {
        let errors = b.last_recovery_errors();
        series.resize(errors.len(), Vec::new());
        for (s, e) in series.iter_mut().zip(errors) {
            if let Some(e) = e {
                s.push((t, *e));
            }
        }
    });
    let mut lines: Vec<Line> = fed
        .names
        .iter()
        .zip(series)
        .filter(|(_, pts)| !pts.is_empty())
        .map(|(name, pts)| {
            let i = cast.frames.index(name);
            Line {
                width: i.map_or(2, |i| cast.width(i)),
                ..Line::solid(name.clone(), vehicle_color(i.unwrap_or(0)), pts)
            }
        })
        .collect();
    let bound = fed.builder.recovered_within_m();
    lines.push(Line {
        label: format!("back within {bound} m (formation.recovered_within_m)"),
        color: RGBColor(150, 150, 150),
        dashed: true,
        width: 1,
        points: vec![(0.0, bound), (cast.t_end, bound)],
    });
    time_figure(
        path,
        title,
        cast.t_end,
        &cast.marks,
        &[Panel {
            title: "formation error: true against the leader, or the brain's own after a hand-over"
                .into(),
            y_label: "formation error [m]".into(),
            lines,
            non_negative: true,
        }],
    )
}

/// A line's first and last point, colour, and whether it is dashed (virtual follower).
type Ends = ((f64, f64), (f64, f64), RGBColor, bool);

/// `leader` for a vehicle called so, else `<name> (leader)`.
fn leader_label(name: &str) -> String {
    if name.contains("leader") {
        name.to_string()
    } else {
        format!("{name} (leader)")
    }
}

fn xy_figure(cast: &Cast, path: &Path, title: &str) -> Result<(), RecordingError> {
    let mut lines: Vec<Line> = Vec::new();
    let mut ends: Vec<Ends> = Vec::new();
    let mut push = |lines: &mut Vec<Line>, line: Line| {
        if let (Some(a), Some(b)) = (line.points.first(), line.points.last()) {
            ends.push((*a, *b, line.color, line.dashed));
        }
        lines.push(line);
    };
    for &i in &cast.leaders {
        let pts = cast.frames.vehicles[i]
            .truth
            .values()
            .map(|t| (t.position_ned_m[0], t.position_ned_m[1]))
            .collect();
        push(
            &mut lines,
            Line::solid(leader_label(cast.name(i)), vehicle_color(i), pts),
        );
    }
    for &i in &cast.followers {
        let pts = cast
            .references(i)
            .map(|r| (r.position_ned_m[0], r.position_ned_m[1]))
            .collect();
        push(
            &mut lines,
            Line::dashed(
                format!("{} virtual follower (generated)", cast.name(i)),
                vehicle_color(i),
                pts,
            ),
        );
        let pts = cast.frames.vehicles[i]
            .truth
            .values()
            .map(|t| (t.position_ned_m[0], t.position_ned_m[1]))
            .collect();
        push(
            &mut lines,
            Line::solid(format!("{} follower", cast.name(i)), vehicle_color(i), pts),
        );
    }

    let root = titled_root(path, (WIDTH, HEIGHT), title)?;
    let marker_note = "triangle: start, square: end";
    let legend_w = legend_width(
        lines
            .iter()
            .map(|l| l.label.as_str())
            .chain(std::iter::once(marker_note)),
    );
    let (chart_area, legend_area) = root.split_horizontally(WIDTH - legend_w);
    // Equal scale on both axes: widen the narrower range to the plot area's aspect.
    let (x0, x1) = padded_range(
        lines.iter().flat_map(|l| l.points.iter().map(|p| p.0)),
        0.06,
    );
    let (y0, y1) = padded_range(
        lines.iter().flat_map(|l| l.points.iter().map(|p| p.1)),
        0.06,
    );
    let (w_px, h_px) = (
        f64::from(WIDTH - legend_w) - 110.0,
        f64::from(HEIGHT) - 120.0,
    );
    let scale = ((x1 - x0) / w_px).max((y1 - y0) / h_px);
    let (xm, ym) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let (hx, hy) = (0.5 * scale * w_px, 0.5 * scale * h_px);
    let (xspan, yspan) = (2.0 * hx, 2.0 * hy);
    let mut chart = ChartBuilder::on(&chart_area)
        .margin(15)
        .x_label_area_size(55)
        .y_label_area_size(80)
        .build_cartesian_2d(xm - hx..xm + hx, ym - hy..ym + hy)
        .map_err(|e| plot_err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("x (north) [m]")
        .y_desc("y (east) [m]")
        .x_label_formatter(&|v| tick_label(*v, xspan))
        .y_label_formatter(&|v| tick_label(*v, yspan))
        .axis_desc_style((FONT, 20))
        .label_style((FONT, 17))
        .light_line_style(BLACK.mix(0.06))
        .bold_line_style(BLACK.mix(0.15))
        .draw()
        .map_err(|e| plot_err(path, e))?;
    let px = pixel_size(&chart, (xm - hx, xm + hx), (ym - hy, ym + hy));
    draw_lines(&mut chart, &lines, px, path)?;
    for (start, end, color, dashed) in &ends {
        let style = if *dashed {
            color.mix(0.9).stroke_width(2)
        } else {
            color.filled()
        };
        chart
            .draw_series(std::iter::once(TriangleMarker::new(*start, 9, style)))
            .map_err(|e| plot_err(path, e))?;
        chart
            .draw_series(std::iter::once(
                EmptyElement::at(*end) + Rectangle::new([(-7, -7), (7, 7)], style),
            ))
            .map_err(|e| plot_err(path, e))?;
    }
    draw_side_legend(
        &legend_area,
        &lines,
        &[marker_note, "(outlined: virtual follower)"],
        path,
    )?;
    root.present().map_err(|e| plot_err(path, e))
}

fn height_figure(cast: &Cast, path: &Path, title: &str) -> Result<(), RecordingError> {
    let mut lines = Vec::new();
    let h = |t: &echelon_messages::Truth| (t.time_s, -t.position_ned_m[2]);
    for &i in &cast.leaders {
        let pts = cast.frames.vehicles[i].truth.values().map(h).collect();
        lines.push(Line::solid(
            leader_label(cast.name(i)),
            vehicle_color(i),
            pts,
        ));
    }
    for &i in &cast.followers {
        let pts = cast
            .references(i)
            .map(|r| (r.time_s, -r.position_ned_m[2]))
            .collect();
        lines.push(Line::dashed(
            format!("{} virtual follower", cast.name(i)),
            vehicle_color(i),
            pts,
        ));
        let pts = cast.frames.vehicles[i].truth.values().map(h).collect();
        lines.push(Line {
            width: cast.width(i),
            ..Line::solid(format!("{} follower", cast.name(i)), vehicle_color(i), pts)
        });
    }
    time_figure(
        path,
        title,
        cast.t_end,
        &cast.marks,
        &[Panel {
            title: "height = -z (NED z points down; floor at 0)".into(),
            y_label: "height -z [m]".into(),
            lines,
            non_negative: true,
        }],
    )
}

fn generator_figure(cast: &Cast, path: &Path, title: &str) -> Result<(), RecordingError> {
    let running = cast.generator_running();
    let pick = |r: &&Reference| !running || r.generator_is_on();
    let series = |f: fn(&Reference) -> f64| -> Vec<Line> {
        cast.followers
            .iter()
            .map(|&i| {
                let pts = cast
                    .references(i)
                    .filter(pick)
                    .map(|r| (r.time_s, f(r)))
                    .collect();
                Line {
                    width: cast.width(i),
                    ..Line::solid(cast.name(i).to_string(), vehicle_color(i), pts)
                }
            })
            .collect()
    };
    let when = if running {
        " (while the generator runs, after the trigger)"
    } else {
        " (the generator never started)"
    };
    time_figure(
        path,
        title,
        cast.t_end,
        &cast.marks,
        &[
            Panel {
                title: format!("e1,x: along the virtual vehicle's heading, eq. (7){when}"),
                y_label: "e1,x [m]".into(),
                lines: series(|r| r.e1_m[0]),
                non_negative: false,
            },
            Panel {
                title: "e1,y: across the virtual vehicle's heading, eq. (7)".into(),
                y_label: "e1,y [m]".into(),
                lines: series(|r| r.e1_m[1]),
                non_negative: false,
            },
            Panel {
                title: "e_z: vertical error, eq. (34) (NED z)".into(),
                y_label: "e_z [m]".into(),
                lines: series(|r| r.e_z_m),
                non_negative: false,
            },
        ],
    )
}

fn tracking_figure(cast: &Cast, path: &Path, title: &str) -> Result<(), RecordingError> {
    let lines = cast
        .followers
        .iter()
        .map(|&i| {
            let v = &cast.frames.vehicles[i];
            let pts = v
                .truth
                .iter()
                .filter_map(|(k, t)| Some((t.time_s, v.tracking_error(*k)?)))
                .collect();
            Line {
                width: cast.width(i),
                ..Line::solid(cast.name(i).to_string(), vehicle_color(i), pts)
            }
        })
        .collect();
    time_figure(
        path,
        title,
        cast.t_end,
        &cast.marks,
        &[Panel {
            title:
                "|p - p_ref|: true position against the reference handed to the tracking controller"
                    .into(),
            y_label: "|p - p_ref| [m]".into(),
            lines,
            non_negative: true,
        }],
    )
}

fn velocity_figure(cast: &Cast, path: &Path, title: &str) -> Result<(), RecordingError> {
    let axis = |c: usize| -> Vec<Line> {
        let mut lines = Vec::new();
        for &i in &cast.followers {
            let v = &cast.frames.vehicles[i];
            let pts = v
                .truth
                .values()
                .map(|t| (t.time_s, t.velocity_ned_mps[c]))
                .collect();
            lines.push(Line {
                width: cast.width(i),
                ..Line::solid(format!("{} follower", cast.name(i)), vehicle_color(i), pts)
            });
            let pts = v
                .reference
                .values()
                .map(|r| (r.time_s, r.ref_velocity_ned_mps[c]))
                .collect();
            lines.push(Line::dashed(
                format!("{} reference", cast.name(i)),
                vehicle_color(i),
                pts,
            ));
        }
        lines
    };
    time_figure(
        path,
        title,
        cast.t_end,
        &cast.marks,
        &[
            Panel {
                title: "v_x (north)".into(),
                y_label: "v_x [m/s]".into(),
                lines: axis(0),
                non_negative: false,
            },
            Panel {
                title: "v_y (east)".into(),
                y_label: "v_y [m/s]".into(),
                lines: axis(1),
                non_negative: false,
            },
            Panel {
                title: "v_z (down: negative is climbing)".into(),
                y_label: "v_z [m/s]".into(),
                lines: axis(2),
                non_negative: false,
            },
        ],
    )
}

fn distance_figure(
    cast: &Cast,
    pairs: &[(usize, usize, &'static str, Option<f64>)],
    path: &Path,
    title: &str,
) -> Result<(), RecordingError> {
    let mut lines = Vec::new();
    let mut sibling = 0usize;
    for &(a, b, relation, design) in pairs {
        let pts = cast.frames.distance_series(a, b);
        let (color, label, dashed) = if relation == "leader-follower" {
            (
                vehicle_color(b),
                format!("{} - {} (leader - follower)", cast.name(a), cast.name(b)),
                false,
            )
        } else {
            sibling += 1;
            (
                PAIR_PALETTE[(sibling - 1) % PAIR_PALETTE.len()],
                format!("{} - {} (followers)", cast.name(a), cast.name(b)),
                true,
            )
        };
        let mut line = if dashed {
            Line::dashed(label, color, pts)
        } else {
            Line::solid(label, color, pts)
        };
        if let Some(d) = design {
            line.label.push_str(&format!(", design {d:.2} m"));
        }
        lines.push(line);
    }
    // The designed distances, thin.
    let mut designs: Vec<f64> = pairs.iter().filter_map(|p| p.3).collect();
    designs.sort_by(f64::total_cmp);
    designs.dedup_by(|a, b| (*a - *b).abs() < 1e-6);
    for d in designs {
        lines.push(Line {
            label: format!("designed {d:.2} m"),
            color: RGBColor(150, 150, 150),
            dashed: true,
            width: 1,
            points: vec![(0.0, d), (cast.t_end, d)],
        });
    }
    time_figure(
        path,
        title,
        cast.t_end,
        &cast.marks,
        &[Panel {
            title: "distance between true positions (3-D)".into(),
            y_label: "distance [m]".into(),
            lines,
            non_negative: true,
        }],
    )
}
