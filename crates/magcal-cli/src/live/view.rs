//! How a live session is shown: the terminal view (ratatui on stderr, in the alternate screen,
//! 80×24 and up) or plain progress lines, and the question asked when a key stops it.

use std::io::Write;
use std::time::Duration;

use anyhow::{Context, Result};
use magcal_core::live::FIRST_FIT;
use magcal_core::metrics::CoverageMap;
use magcal_core::uncertainty::Turn;

use super::Session;

/// Where the session is shown.
pub(super) enum View {
    /// Lines on stderr, at most one a second (none when quiet).
    Plain { quiet: bool },
    /// The terminal view on stderr.
    Terminal(Box<Tui>),
}

impl View {
    pub(super) fn draws_coverage(&self) -> bool {
        matches!(self, View::Terminal(_))
    }

    pub(super) fn print(&mut self, session: &mut Session, name: &str) {
        if let View::Plain { quiet: false } = self {
            let _ = writeln!(std::io::stderr(), "magcal-cli live: {}", Figures::of(session).line(name));
        }
    }

    pub(super) fn draw(&mut self, session: &mut Session, name: &str, question: Option<&str>) -> Result<()> {
        match self {
            View::Terminal(t) => t.draw(session, name, question),
            View::Plain { .. } => Ok(()),
        }
    }

    /// Whether a stop key (q, Esc, Enter, Ctrl-C) has been pressed.
    pub(super) fn stop_key(&mut self) -> Result<bool> {
        match self {
            View::Terminal(_) => Ok(matches!(Tui::key()?, Some(Key::Stop))),
            View::Plain { .. } => Ok(false),
        }
    }

    /// Asks whether to keep the calibration: `Some(keep)`, or `None` to go on.
    pub(super) fn ask(&mut self, session: &mut Session, name: &str) -> Result<Option<bool>> {
        let View::Terminal(t) = self else { return Ok(None) };
        let verdict = match session.latest() {
            Some(Ok(cal)) if cal.quality.as_ref().is_some_and(|q| q.warnings.refusal().is_none()) => {
                "within the tolerance"
            }
            Some(Ok(_)) => "above the tolerance",
            _ => "no calibration yet",
        };
        let question = format!("Stop: keep the calibration ({verdict})? y/n, other key: go on");
        t.draw(session, name, Some(&question))?;
        loop {
            match Tui::key_blocking()? {
                Key::Char('y') | Key::Char('Y') => return Ok(Some(true)),
                Key::Char('n') | Key::Char('N') => return Ok(Some(false)),
                Key::Stop | Key::Char(_) => return Ok(None),
                Key::Other => {}
            }
        }
    }

    pub(super) fn close(&mut self) {
        if let View::Terminal(t) = self {
            t.close();
        }
    }
}

/// The session's figures, as both views show them.
struct Figures {
    readings: usize,
    /// Readings a second, lately.
    rate: f64,
    bad: usize,
    /// Lines or messages.
    bad_what: &'static str,
    /// What the latest fit says, a line each, or why there is no fit yet.
    verdict: Vec<String>,
    /// The tolerance over the predicted error, when both are known (1 or more: done).
    progress: Option<f64>,
    /// What to turn next, by the latest fit.
    turns: Vec<Turn>,
    unit: magcal_io::figures::Unit,
}

impl Figures {
    fn of(session: &mut Session) -> Self {
        let rate = session.rate();
        let field = session.latest().and_then(|l| l.ok()).map_or(1.0, |c| c.field);
        let unit = magcal_io::figures::Unit::of(session.units.as_deref(), field);
        let show = |v: f64| format!("{}{}", sig3(unit.scaled(v)), unit.suffix());
        let mut verdict = Vec::new();
        let mut progress = None;
        let mut turns = Vec::new();
        match session.latest() {
            None if session.found.is_none() => verdict.push("waiting for the first readings".into()),
            None => verdict.push(format!("waiting for {FIRST_FIT} readings")),
            Some(Err(e)) => verdict.push(format!("no calibration yet: {e}")),
            Some(Ok(cal)) => {
                let q = cal.quality.as_ref().expect("calibrate() always measures quality");
                verdict.push(format!("fit: {} ellipsoid{}", cal.fit, if q.refined { ", refined" } else { "" }));
                verdict.push(format!("coverage {:.0}% of the sphere", 100.0 * q.coverage));
                match &q.uncertainty {
                    Some(u) if u.trusted() => {
                        verdict.push(format!("predicted error {}", show(u.rms)));
                        progress = q.tolerance.map(|t| t / u.rms);
                    }
                    Some(u) => verdict.push(format!(
                        "predicted error unknown: {}",
                        u.doubt.map(|d| d.to_string()).unwrap_or_default()
                    )),
                    None => verdict.push("predicted error unknown".into()),
                }
                if let Some(t) = q.tolerance {
                    verdict.push(format!("tolerance {}", show(t)));
                }
                verdict.push(format!("|h| std {} -> {}", sig3(unit.scaled(q.before.std)), show(q.after.std)));
                verdict.push(format!("field B {}", show(cal.field)));
                turns = q.uncertainty.iter().flat_map(|u| u.guidance.turns.into_iter().flatten()).collect();
            }
        }
        Self {
            readings: session.samples().len(),
            rate,
            bad: session.bad,
            bad_what: session.unit_of_input(),
            verdict,
            progress,
            turns,
            unit,
        }
    }

    /// One line: the plain view's.
    fn line(&self, name: &str) -> String {
        let mut line = format!(
            "{name}: {} readings ({:.0}/s), {} bad {}; {}",
            self.readings,
            self.rate,
            self.bad,
            self.bad_what,
            self.verdict.join("; ")
        );
        if let Some(t) = self.turns.first() {
            line += &format!("; next: {t}");
        }
        line
    }
}

/// Three significant digits.
fn sig3(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let digits = (2 - v.abs().log10().floor() as i32).max(0) as usize;
    if (1e-3..1e6).contains(&v.abs()) { format!("{v:.digits$}") } else { format!("{v:.2e}") }
}

enum Key {
    Stop,
    Char(char),
    Other,
}

/// The terminal view: ratatui on stderr, in the alternate screen.
pub(super) struct Tui {
    terminal: ratatui::Terminal<ratatui::backend::CrosstermBackend<std::io::Stderr>>,
    open: bool,
}

/// Each hemisphere's disc, in characters (two characters a square).
const DISC_COLS: usize = 21;
const DISC_ROWS: usize = 11;

impl Tui {
    pub(super) fn open() -> Result<Self> {
        use ratatui::crossterm::{cursor, execute, terminal};
        terminal::enable_raw_mode().context("cannot set up the terminal")?;
        execute!(std::io::stderr(), terminal::EnterAlternateScreen, cursor::Hide)
            .context("cannot set up the terminal")?;
        let terminal = ratatui::Terminal::new(ratatui::backend::CrosstermBackend::new(std::io::stderr()))?;
        Ok(Self { terminal, open: true })
    }

    fn close(&mut self) {
        use ratatui::crossterm::{cursor, execute, terminal};
        if std::mem::take(&mut self.open) {
            let _ = execute!(std::io::stderr(), terminal::LeaveAlternateScreen, cursor::Show);
            let _ = terminal::disable_raw_mode();
        }
    }

    fn key() -> Result<Option<Key>> {
        use ratatui::crossterm::event;
        if event::poll(Duration::ZERO)? { Ok(Some(Self::key_blocking()?)) } else { Ok(None) }
    }

    fn key_blocking() -> Result<Key> {
        use ratatui::crossterm::event::{self, KeyCode, KeyEventKind, KeyModifiers};
        Ok(match event::read()? {
            event::Event::Key(k) if k.kind == KeyEventKind::Press => match k.code {
                KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => Key::Stop,
                KeyCode::Char('q') | KeyCode::Esc | KeyCode::Enter => Key::Stop,
                KeyCode::Char(c) => Key::Char(c),
                _ => Key::Other,
            },
            _ => Key::Other,
        })
    }

    fn draw(&mut self, session: &mut Session, name: &str, question: Option<&str>) -> Result<()> {
        use ratatui::layout::{Constraint, Layout};
        use ratatui::style::{Color, Modifier, Style};
        use ratatui::text::{Line, Span};
        use ratatui::widgets::{Block, LineGauge, Paragraph, Wrap};

        let f = Figures::of(session);
        let discs = disc_lines(session.coverage.as_ref(), &f.turns);
        let first_bad = session.first_bad.clone();
        let elapsed = session.started.elapsed().as_secs_f64();
        self.terminal.draw(|frame| {
            let outer = Block::bordered().title(format!(" magcal live: {name} "));
            let area = outer.inner(frame.area());
            frame.render_widget(outer, frame.area());
            let [top, gauge, guide, _, keys] = Layout::vertical([
                Constraint::Length(DISC_ROWS as u16 + 1),
                Constraint::Length(1),
                Constraint::Length(5),
                Constraint::Min(0),
                Constraint::Length(1),
            ])
            .areas(area);
            let [left, right] =
                Layout::horizontal([Constraint::Length(2 * DISC_COLS as u16 + 5), Constraint::Min(20)]).areas(top);

            let mut lines =
                vec![Line::from(format!(" {:^w$}   {:^w$}", "z>0, x right, y up", "z<0, seen from +z", w = DISC_COLS))];
            for row in &discs {
                let spans: Vec<Span> = row
                    .iter()
                    .map(|&(c, kind)| {
                        let style = match kind {
                            Cell::Hit => Style::default().fg(Color::Green),
                            Cell::Empty => Style::default().fg(Color::DarkGray),
                            Cell::Turn => Style::default().fg(Color::Yellow).add_modifier(Modifier::BOLD),
                            Cell::Outside => Style::default(),
                        };
                        Span::styled(c.to_string(), style)
                    })
                    .collect();
                lines.push(Line::from(spans));
            }
            frame.render_widget(Paragraph::new(lines), left);

            let mut figures = vec![
                Line::from(format!("readings {} ({:.0}/s)", f.readings, f.rate)),
                Line::from(format!("elapsed {elapsed:.0} s, bad {} {}", f.bad_what, f.bad)),
            ];
            figures.extend(f.verdict.iter().map(|v| Line::from(v.clone())));
            if let Some(b) = &first_bad {
                figures.push(Line::styled(format!("first bad: {b}"), Style::default().fg(Color::Red)));
            }
            frame.render_widget(Paragraph::new(figures).wrap(Wrap { trim: true }), right);

            // How far the predicted error is from the tolerance: full when within it.
            let ratio = f.progress.unwrap_or(0.0).clamp(0.0, 1.0);
            let label = match f.progress {
                Some(p) if p >= 1.0 => "within the tolerance: confirming on more readings".to_string(),
                Some(p) => format!("tolerance / predicted error {:.0}%", 100.0 * p),
                None => "predicted error not known yet".to_string(),
            };
            frame.render_widget(
                LineGauge::default().ratio(ratio).label(label).filled_style(Style::default().fg(Color::Green)),
                gauge,
            );

            let guidance: Vec<Line> = if f.turns.is_empty() {
                vec![Line::from("turn the sensor through every orientation you can")]
            } else {
                f.turns
                    .iter()
                    .enumerate()
                    .map(|(i, t)| {
                        Line::from(vec![
                            Span::styled(
                                format!("{} ", i + 1),
                                Style::default().fg(Color::Yellow).add_modifier(Modifier::BOLD),
                            ),
                            Span::raw(format!("{t} -> {}{}", sig3(f.unit.scaled(t.predicted_after)), f.unit.suffix())),
                        ])
                    })
                    .collect()
            };
            frame.render_widget(
                Paragraph::new(guidance).block(Block::bordered().title(" what to turn next (predicted error then) ")),
                guide,
            );
            let bottom = question.map_or_else(
                || Line::from("q, Esc, Enter or Ctrl-C: stop (and choose whether to keep the calibration)"),
                |q| Line::styled(q.to_string(), Style::default().add_modifier(Modifier::REVERSED)),
            );
            frame.render_widget(Paragraph::new(bottom), keys);
        })?;
        Ok(())
    }
}

impl Drop for Tui {
    fn drop(&mut self) {
        self.close();
    }
}

#[derive(Clone, Copy, PartialEq, Debug)]
enum Cell {
    Outside,
    Hit,
    Empty,
    Turn,
}

/// The two hemispheres of calibrated directions, side by side, each in the Lambert azimuthal
/// equal-area projection seen from its pole (x to the right, y up; the coverage grid's cells,
/// the same as the report's): filled where a sample has gone, the turns to make numbered.
fn disc_lines(map: Option<&CoverageMap>, turns: &[Turn]) -> Vec<Vec<(char, Cell)>> {
    let half = (DISC_COLS as f64 / 2.0, DISC_ROWS as f64 / 2.0);
    let mut rows = vec![vec![(' ', Cell::Outside); 2 * DISC_COLS + 4]; DISC_ROWS];
    for (disc, sign) in [(0usize, 1.0f64), (1, -1.0)] {
        let left = 1 + disc * (DISC_COLS + 3);
        for (r, row) in rows.iter_mut().enumerate() {
            for c in 0..DISC_COLS {
                let u = (c as f64 + 0.5 - half.0) / half.0;
                let v = (half.1 - (r as f64 + 0.5)) / half.1;
                let rho2 = u * u + v * v;
                if rho2 > 1.0 {
                    continue;
                }
                // r = √(1 − |z|) is equal-area (see report.rs).
                let z = 1.0 - rho2;
                let h = (1.0 - z * z).max(0.0).sqrt() / rho2.sqrt().max(1e-12);
                let dir = [u * h, v * h, sign * z];
                row[left + c] = match map {
                    Some(m) if m.hits()[m.grid().cell(dir)] > 0 => ('█', Cell::Hit),
                    _ => ('·', Cell::Empty),
                };
            }
        }
        for (i, t) in turns.iter().enumerate() {
            let d = t.direction;
            if (d[2] >= 0.0) != (sign > 0.0) {
                continue;
            }
            let rho = (1.0 - d[2].abs()).max(0.0).sqrt();
            let h = (d[0] * d[0] + d[1] * d[1]).sqrt().max(1e-12);
            let (u, v) = (d[0] / h * rho, d[1] / h * rho);
            let c = ((u * half.0 + half.0).floor() as usize).min(DISC_COLS - 1);
            let r = ((half.1 - v * half.1).floor() as usize).min(DISC_ROWS - 1);
            rows[r][left + c] = (char::from(b'1' + i as u8), Cell::Turn);
        }
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_discs_show_a_hemisphere_covered_and_a_turn_on_the_other() {
        let mut map = CoverageMap::new();
        for i in 0..20_000 {
            let d = magcal_core::metrics::fibonacci_direction(i, 20_000);
            if d[2] > 0.0 {
                map.push(d);
            }
        }
        let turn = Turn { direction: [0.0, 0.0, -1.0], predicted_after: 1.0 };
        let rows = disc_lines(Some(&map), &[turn]);
        let count = |range: std::ops::Range<usize>, kind: Cell| {
            rows.iter().flat_map(|r| r[range.clone()].iter()).filter(|(_, k)| *k == kind).count()
        };
        let (upper, lower) = (1..1 + DISC_COLS, 4 + DISC_COLS..4 + 2 * DISC_COLS);
        assert_eq!(count(upper.clone(), Cell::Empty), 0);
        assert!(count(upper, Cell::Hit) > 100);
        // The −z hemisphere is empty but for the cells the +z cells' grid shares at the equator.
        assert!(count(lower.clone(), Cell::Hit) < count(lower.clone(), Cell::Empty) / 4);
        // The −z pole, at the centre of the right disc.
        assert_eq!(rows[DISC_ROWS / 2][4 + DISC_COLS + DISC_COLS / 2], ('1', Cell::Turn));
    }

    #[test]
    fn three_significant_digits() {
        assert_eq!(sig3(0.012345), "0.0123");
        assert_eq!(sig3(48123.0), "48123");
        assert_eq!(sig3(1.5), "1.50");
        assert_eq!(sig3(3e-9), "3.00e-9");
    }
}
