//! How the pendant looks: the status bar (with the quick-stop key always on it, and the CAN
//! bus state whenever it is not error-active), the joints, the tool pose, the task's plane,
//! the learned D map as a heat image, the replay gauge, the event log and the help overlay.

use std::f64::consts::PI;

use arm_interface::{BusState, DriveState, JointSet, Phase};
use planner::Path;
use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style, Stylize};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Circle, Context, Line as Segment, Points, Rectangle};
use ratatui::widgets::{Block, Clear, Gauge, Paragraph, Row, Table, Widget, Wrap};

use crate::app::{App, KEYS, Level};
use crate::plane::Slice;

impl Widget for &App {
    fn render(self, area: Rect, buf: &mut Buffer) {
        let [status, body, gauge, log] = Layout::vertical([
            Constraint::Length(1),
            Constraint::Min(12),
            Constraint::Length(1),
            Constraint::Length(8),
        ])
        .areas(area);
        self.render_status(status, buf);
        let [left, plane, heat] = Layout::horizontal([
            Constraint::Length(62),
            Constraint::Fill(1),
            Constraint::Fill(1),
        ])
        .areas(body);
        let [joints, pose] =
            Layout::vertical([Constraint::Length(9), Constraint::Min(5)]).areas(left);
        self.render_joints(joints, buf);
        self.render_pose(pose, buf);
        self.render_plane(plane, buf);
        self.render_heat(heat, buf);
        self.render_gauge(gauge, buf);
        self.render_log(log, buf);
        if self.help {
            render_help(area, buf);
        }
    }
}

fn phase_style(phase: &Phase) -> Style {
    match phase {
        Phase::QuickStopped { .. } => Style::new().white().on_red().bold(),
        Phase::Teaching { floating: true } => Style::new().black().on_green().bold(),
        Phase::Teaching { floating: false } => Style::new().black().on_yellow(),
        Phase::Tracking => Style::new().black().on_cyan(),
        Phase::Holding => Style::new().green(),
        _ => Style::new(),
    }
}

impl App {
    fn render_status(&self, area: Rect, buf: &mut Buffer) {
        let phase = self.state.phase;
        let mut spans = vec![
            Span::styled(" SPACE = QUICK STOP ", Style::new().white().on_red().bold()),
            Span::raw(" "),
            Span::styled(format!(" {phase} "), phase_style(&phase)),
        ];
        // Shown only when it is news: a warning in the log's warning colour, a bus that has
        // stopped (or would stop) the arm in its fault colour.
        match self.state.bus {
            BusState::ErrorActive => {}
            BusState::ErrorWarning => spans.push(Span::styled(
                "  CAN bus error-warning",
                Style::new().yellow(),
            )),
            bus @ (BusState::ErrorPassive | BusState::BusOff) => spans.push(Span::styled(
                format!("  CAN bus {bus}"),
                Style::new().red().bold(),
            )),
        }
        // Joints without a position reference: enable is refused until they have homed.
        let unreferenced = JointSet::where_flag(&self.state.referenced, false);
        if phase != Phase::Offline && !unreferenced.is_empty() {
            spans.push(Span::styled(
                format!("  not referenced: {unreferenced} (h homes)"),
                Style::new().yellow().bold(),
            ));
        }
        if let Phase::Teaching { floating } = phase {
            // The mode too: on a terminal without releases a tap floats for the grace.
            let keys = self.enabling.reports();
            spans.push(Span::raw(if floating {
                format!("  enabling: HELD [{keys}]")
            } else {
                format!("  enabling: released (hold Enter) [{keys}]")
            }));
        }
        if let Some(rec) = &self.recorder {
            spans.push(Span::styled(
                format!(
                    "  ● REC {} {:.1} s ({})",
                    rec.target()
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default(),
                    rec.elapsed(self.state.time).as_secs_f64(),
                    rec.samples()
                ),
                Style::new().red().bold(),
            ));
        }
        spans.push(Span::raw(format!(
            "  demos {}  aoi {:.3}  sat {:.2}",
            self.demos.len(),
            self.learning.aoi,
            self.learning.sat,
        )));
        if self.learning.forget < 1.0 {
            spans.push(Span::raw(format!("  forget {:.1}", self.learning.forget)));
        }
        spans.push(Span::raw(format!("  speed {:.0} %", self.speed * 100.0)));
        if self.learning_pending {
            spans.push(Span::styled("  learning…", Style::new().yellow()));
        }
        spans.push(Span::raw("  ? help"));
        Paragraph::new(Line::from(spans)).render(area, buf);
    }

    fn render_joints(&self, area: Rect, buf: &mut Buffer) {
        let s = &self.state;
        let limits = self.config.model.limits();
        let rows = (0..arm_model::MANFRED_DOF).map(|i| {
            let q = s.position[i];
            let l = limits[i];
            let margin = (q - l.lower).min(l.upper - q);
            let near = margin < 0.1 * (l.upper - l.lower).min(2.0 * PI);
            let drive = s.drives[i];
            // `?`: counted from power-up, not referenced (homing sets it).
            let unreferenced = s.phase != Phase::Offline && !s.referenced[i];
            Row::new(vec![
                format!("q{}", i + 1),
                format!(
                    "{:+8.2}°{}",
                    q.to_degrees(),
                    if unreferenced { "?" } else { "" }
                ),
                format!("{:+6.2}", s.velocity[i]),
                format!("{:+7.2}", s.torque[i]),
                short_drive(drive).to_owned(),
                limit_bar(q, l.lower, l.upper, 12),
                format!("{:5.0}°", margin.to_degrees()),
            ])
            .style(if unreferenced {
                Style::new().yellow()
            } else if near {
                Style::new().red()
            } else {
                Style::new()
            })
        });
        let widths = [
            Constraint::Length(3),
            Constraint::Length(10),
            Constraint::Length(6),
            Constraint::Length(7),
            Constraint::Length(8),
            Constraint::Length(12),
            Constraint::Length(6),
        ];
        Table::new(rows, widths)
            .header(
                Row::new(vec![
                    "", "position", "rad/s", "N m", "drive", "limits", "margin",
                ])
                .style(Style::new().add_modifier(Modifier::BOLD)),
            )
            .block(Block::bordered().title(" joints "))
            .render(area, buf);
    }

    fn render_pose(&self, area: Rect, buf: &mut Buffer) {
        let t = &self.state.tool;
        let p = t.translation.vector;
        let (roll, pitch, yaw) = t.rotation.euler_angles();
        let here = self.space_point();
        let mut lines = vec![
            Line::from(format!(
                "x {:+.4} m   y {:+.4} m   z {:+.4} m",
                p.x, p.y, p.z
            )),
            Line::from(format!(
                "roll {:+7.2}°  pitch {:+7.2}°  yaw {:+7.2}°",
                roll.to_degrees(),
                pitch.to_degrees(),
                yaw.to_degrees()
            )),
            Line::from(format!(
                "task ({}) = ({})",
                self.columns.join(", "),
                here.iter()
                    .map(|v| format!("{v:.4}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )),
        ];
        if !self.config.task.space.contains(&here) {
            lines.push(Line::styled(
                "the tool is outside the task's space",
                Style::new().yellow(),
            ));
        }
        if self.learning.forget < 1.0 && !self.demos.is_empty() {
            lines.push(Line::from(format!(
                "demo weights, oldest first: {}",
                crate::app::weights_text(&self.learning.weights(self.demos.len()))
            )));
        }
        lines.extend(self.payload_lines());
        Paragraph::new(lines)
            .block(Block::bordered().title(" tool "))
            .render(area, buf);
    }

    /// The payload in effect (or its input, while open) and, while the arm floats, the drift.
    fn payload_lines(&self) -> Vec<Line<'static>> {
        let mut lines = Vec::new();
        match &self.payload_input {
            Some(input) => lines.push(Line::styled(
                format!(
                    "payload: {}_  kg[,x,y,z mm]; Enter sets, Esc cancels",
                    input.text()
                ),
                Style::new().black().on_yellow(),
            )),
            None => lines.push(Line::from(format!(
                "payload {}   (w sets)",
                crate::payload::describe(&self.state.payload)
            ))),
        }
        if self.state.phase == (Phase::Teaching { floating: true }) {
            lines.push(match self.drift.drift() {
                Some(d) if d.speed() >= crate::payload::DRIFT_STILL => {
                    Line::styled(d.to_string(), Style::new().yellow().bold())
                }
                Some(d) => Line::styled(d.to_string(), Style::new().green()),
                None => Line::from("drift: measured while no jog key moves the hand"),
            });
        }
        lines
    }

    /// The arm's point in the task's space.
    pub(crate) fn space_point(&self) -> Vec<f64> {
        let p = self.state.tool.translation.vector;
        self.columns
            .iter()
            .map(|c| match c.as_str() {
                "x" => p.x,
                "y" => p.y,
                "z" => p.z,
                q => q
                    .strip_prefix('q')
                    .and_then(|d| d.parse::<usize>().ok())
                    .and_then(|i| i.checked_sub(1))
                    .and_then(|i| self.state.position.get(i).copied())
                    .unwrap_or(f64::NAN),
            })
            .collect()
    }

    /// The slice the canvas and the D map show: through the plan's goal once there is a
    /// plan (the D map's own cells), else the task's goal.
    pub(crate) fn slice(&self) -> Slice {
        let space = &self.config.task.space;
        match &self.plan {
            Some(plan) => Slice::through(space, Some(plan.goal())),
            None => {
                let goal = self.config.task.goal().map(|(g, _)| g);
                Slice::through(space, goal.as_deref())
            }
        }
    }

    fn render_plane(&self, area: Rect, buf: &mut Buffer) {
        let space = &self.config.task.space;
        let (lo, hi) = (space.lower(), space.upper());
        let two = space.ndim() >= 2;
        let (x_bounds, y_bounds) = if two {
            ([lo[0], hi[0]], [lo[1], hi[1]])
        } else {
            ([lo[0], hi[0]], [-1.0, 1.0])
        };
        let xy = |p: &[f64]| (p[0], if two { p[1] } else { 0.0 });
        let slice = self.slice();
        let cut = slice.label(space);
        let axes = format!(
            "{} / {}",
            self.columns.first().map(String::as_str).unwrap_or("?"),
            self.columns.get(1).map(String::as_str).unwrap_or("-")
        );
        let title = if cut.is_empty() {
            format!(" plane {axes} · demos yellow, learned cyan, preview magenta ")
        } else {
            format!(" plane {axes} at {cut} · demos yellow, learned cyan, preview magenta ")
        };
        let block = Block::bordered().title(title);
        let here = self.space_point();
        let goal = self.config.task.goal().map(|(g, _)| g);
        // Braille: 2 x 4 dots per cell (images exist only in 2-D, without a slice label).
        let inside = block.inner(area);
        let image_dots = self.image_grid.as_ref().map_or_else(Vec::new, |grid| {
            crate::plane::dots(
                space,
                grid,
                2 * usize::from(inside.width),
                4 * usize::from(inside.height),
            )
        });
        let canvas = Canvas::default()
            .marker(Marker::Braille)
            .x_bounds(x_bounds)
            .y_bounds(y_bounds)
            .paint(|ctx| {
                if !image_dots.is_empty() {
                    ctx.draw(&Points {
                        coords: &image_dots,
                        color: Color::DarkGray,
                    });
                }
                for o in &self.config.task.obstacles {
                    match o {
                        planner::task::Obstacle::Box { lower, upper } => {
                            if !slice.cuts_box(lower, upper) {
                                continue;
                            }
                            let (x0, y0) = xy(lower);
                            let (x1, y1) = xy(upper);
                            ctx.draw(&Rectangle {
                                x: x0,
                                y: y0,
                                width: x1 - x0,
                                height: y1 - y0,
                                color: Color::Gray,
                            });
                        }
                        planner::task::Obstacle::Sphere { centre, radius } => {
                            let Some(radius) = slice.cut_ball(centre, *radius) else {
                                continue;
                            };
                            let (x, y) = xy(centre);
                            ctx.draw(&Circle {
                                x,
                                y,
                                radius,
                                color: Color::Gray,
                            });
                        }
                        // Drawn above from the occupancy grid.
                        planner::task::Obstacle::Image(_) => {}
                    }
                }
                ctx.layer();
                // Older demonstrations fade as forgetting weighs them down.
                let weights = self.learning.weights(self.demos.len());
                for (d, &w) in self.demos.iter().zip(&weights) {
                    let color = if w >= 0.5 {
                        Color::Yellow
                    } else if w >= 0.1 {
                        Color::Rgb(150, 130, 0)
                    } else {
                        Color::DarkGray
                    };
                    polyline(ctx, d.points(), &xy, color);
                }
                if let Some(p) = &self.learned_path {
                    draw_path(ctx, p, &xy, Color::Cyan);
                }
                if let Some(p) = &self.preview {
                    draw_path(ctx, p, &xy, Color::Magenta);
                }
                ctx.layer();
                if let Some(g) = &goal {
                    let (x, y) = xy(g);
                    ctx.print(x, y, Span::styled("G", Style::new().green().bold()));
                }
                if here.iter().all(|v| v.is_finite()) {
                    let (x, y) = xy(&here);
                    ctx.print(x, y, Span::styled("@", Style::new().white().bold()));
                }
            });
        if cut.is_empty() {
            canvas.block(block).render(area, buf);
            return;
        }
        // The title may be cut short on a narrow screen, so the slice is also the first line
        // inside, wrapped: it is always readable.
        let inner = block.inner(area);
        block.render(area, buf);
        let text = format!("slice {cut} (obstacles cut, paths projected)");
        let rows = wrapped_rows(&text, inner.width).min(inner.height / 2);
        let [label, rest] =
            Layout::vertical([Constraint::Length(rows), Constraint::Fill(1)]).areas(inner);
        Paragraph::new(text)
            .style(Style::new().italic())
            .wrap(Wrap { trim: true })
            .render(label, buf);
        canvas.render(rest, buf);
    }

    fn render_heat(&self, area: Rect, buf: &mut Buffer) {
        let block = Block::bordered().title(match &self.plan {
            Some(plan) => {
                let cut = Slice::through(plan.space(), Some(plan.goal())).label(plan.space());
                if cut.is_empty() {
                    format!(" learned D (max {:.3}) ", self.d_max)
                } else {
                    format!(" learned D (max {:.3}) at {cut} ", self.d_max)
                }
            }
            None => " learned D: press l to learn ".to_owned(),
        });
        let inner = block.inner(area);
        block.render(area, buf);
        let Some(plan) = &self.plan else { return };
        let space = plan.space();
        let d = plan.d();
        let w = plan.w();
        let shape = space.shape();
        let n = space.ndim();
        let mut idx = space.cell_index(plan.goal()).unwrap_or_else(|| vec![0; n]);
        let (cols, rows) = (usize::from(inner.width), 2 * usize::from(inner.height));
        if cols == 0 || rows == 0 {
            return;
        }
        let ny = if n >= 2 { shape[1] } else { 1 };
        let mut colour = |px: usize, py: usize| -> Color {
            idx[0] = (px * shape[0] / cols).min(shape[0] - 1);
            if n >= 2 {
                // Row 0 of the picture is the top: the upper end of the second axis.
                idx[1] = ny - 1 - (py * ny / rows).min(ny - 1);
            }
            let (Some(dv), Some(wv)) = (d.get(&idx), w.get(&idx)) else {
                return Color::Reset;
            };
            if *wv <= 0.0 {
                Color::Rgb(60, 60, 60)
            } else if !dv.is_finite() {
                Color::Black
            } else {
                let [r, g, b] = planner::picture::viridis(dv / self.d_max);
                Color::Rgb(r, g, b)
            }
        };
        for cy in 0..inner.height {
            for cx in 0..inner.width {
                let (px, py) = (usize::from(cx), 2 * usize::from(cy));
                let top = colour(px, py);
                let bottom = colour(px, py + 1);
                if let Some(cell) = buf.cell_mut((inner.x + cx, inner.y + cy)) {
                    cell.set_symbol("▀").set_fg(top).set_bg(bottom);
                }
            }
        }
    }

    fn render_gauge(&self, area: Rect, buf: &mut Buffer) {
        let (ratio, label) = match (self.state.track, self.state.phase) {
            (Some(t), Phase::Tracking) => (
                t.fraction(),
                format!(
                    "replay {:.0} % ({}/{})  speed {:.0} %{}",
                    t.fraction() * 100.0,
                    t.index + 1,
                    t.len,
                    self.speed * 100.0,
                    if t.push == arm_interface::TrackPush::Yielding {
                        "  giving way to a push".to_owned()
                    } else if self.paused && t.rate == 0.0 {
                        "  PAUSED (b resumes)".to_owned()
                    } else if t.rate < 1.0 {
                        format!("  playing at {:.0} % of its timing", t.rate * 100.0)
                    } else {
                        String::new()
                    }
                ),
            ),
            (Some(t), _) => (
                t.fraction(),
                format!("last replay {:.0} %", t.fraction() * 100.0),
            ),
            (None, _) => (0.0, "no replay yet (p preview, g replay)".to_owned()),
        };
        Gauge::default()
            .ratio(ratio.clamp(0.0, 1.0))
            .label(label)
            .gauge_style(Style::new().cyan().on_black())
            .render(area, buf);
    }

    fn render_log(&self, area: Rect, buf: &mut Buffer) {
        let block = Block::bordered().title(" events ");
        let height = usize::from(block.inner(area).height);
        let skip = self.log.len().saturating_sub(height);
        let lines: Vec<Line> = self
            .log
            .iter()
            .skip(skip)
            .map(|l| {
                let style = match l.level {
                    Level::Info => Style::new(),
                    Level::Warn => Style::new().yellow(),
                    Level::Fault => Style::new().red().bold(),
                };
                Line::styled(format!("{:9.3} s  {}", l.at.as_secs_f64(), l.text), style)
            })
            .collect();
        Paragraph::new(lines).block(block).render(area, buf);
    }
}

fn render_help(area: Rect, buf: &mut Buffer) {
    let width = 52.min(area.width);
    let height = (KEYS.len() as u16 + 4).min(area.height);
    let popup = Rect {
        x: area.x + (area.width - width) / 2,
        y: area.y + (area.height - height) / 2,
        width,
        height,
    };
    Clear.render(popup, buf);
    let mut lines: Vec<Line> = KEYS
        .iter()
        .map(|(k, what)| Line::from(format!(" {k:>10}  {what}")))
        .collect();
    lines.push(Line::from(""));
    lines.push(Line::from(" any key closes this; Space still stops").italic());
    Paragraph::new(lines)
        .block(Block::bordered().title(" keys "))
        .render(popup, buf);
}

/// Lines `text` takes when wrapped at words to `width` columns (as `Wrap` does for text
/// whose words fit the width).
fn wrapped_rows(text: &str, width: u16) -> u16 {
    let width = usize::from(width.max(1));
    let mut rows = 1u16;
    let mut used = 0;
    for word in text.split_whitespace() {
        let w = word.chars().count();
        let need = if used == 0 { w } else { used + 1 + w };
        if need <= width || used == 0 {
            used = need;
        } else {
            rows += 1;
            used = w;
        }
        // A word longer than the line takes the rows it spills over.
        while used > width {
            rows += 1;
            used -= width;
        }
    }
    rows
}

fn short_drive(d: DriveState) -> &'static str {
    match d {
        DriveState::Offline => "offline",
        DriveState::NotReadyToSwitchOn => "not rdy",
        DriveState::SwitchOnDisabled => "sw.dis",
        DriveState::ReadyToSwitchOn => "ready",
        DriveState::SwitchedOn => "sw.on",
        DriveState::OperationEnabled => "enabled",
        DriveState::QuickStopActive => "QSTOP",
        DriveState::FaultReactionActive => "FAULT..",
        DriveState::Fault => "FAULT",
    }
}

/// `|----●-----|`: where `q` sits between its limits (a continuous joint shows a ring).
pub(crate) fn limit_bar(q: f64, lower: f64, upper: f64, width: usize) -> String {
    let inner = width.saturating_sub(2).max(1);
    if !(lower.is_finite() && upper.is_finite()) || upper <= lower {
        return format!("({})", "~".repeat(inner));
    }
    let f = ((q - lower) / (upper - lower)).clamp(0.0, 1.0);
    let at = ((f * (inner - 1) as f64).round() as usize).min(inner - 1);
    let mut s = String::from("|");
    for i in 0..inner {
        s.push(if i == at { '●' } else { '-' });
    }
    s.push('|');
    s
}

fn polyline<'a>(
    ctx: &mut Context,
    points: impl Iterator<Item = &'a [f64]>,
    xy: &dyn Fn(&[f64]) -> (f64, f64),
    color: Color,
) {
    let mut last: Option<(f64, f64)> = None;
    for p in points {
        let (x, y) = xy(p);
        if let Some((x0, y0)) = last {
            ctx.draw(&Segment {
                x1: x0,
                y1: y0,
                x2: x,
                y2: y,
                color,
            });
        }
        last = Some((x, y));
    }
}

fn draw_path(ctx: &mut Context, p: &Path, xy: &dyn Fn(&[f64]) -> (f64, f64), color: Color) {
    polyline(ctx, p.points(), xy, color);
}

#[cfg(test)]
mod tests {
    use super::{limit_bar, wrapped_rows};

    #[test]
    fn wrapped_rows_counts_word_wrapped_lines() {
        assert_eq!(wrapped_rows("slice z = 0.355 m", 40), 1);
        assert_eq!(
            wrapped_rows("slice z = 0.355 m", 9),
            2,
            "slice z = / 0.355 m"
        );
        assert_eq!(wrapped_rows("abcdefghij", 4), 3);
    }

    #[test]
    fn the_limit_bar_puts_the_marker_where_the_joint_is() {
        assert_eq!(limit_bar(0.0, -1.0, 1.0, 7), "|--●--|");
        assert_eq!(limit_bar(-1.0, -1.0, 1.0, 7), "|●----|");
        assert_eq!(limit_bar(5.0, -1.0, 1.0, 7), "|----●|");
        assert_eq!(limit_bar(0.0, f64::NEG_INFINITY, 1.0, 7), "(~~~~~)");
    }
}
