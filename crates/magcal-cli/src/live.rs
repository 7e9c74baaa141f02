//! `magcal-cli live`: calibrate while the sensor is turned.
//!
//! A reader thread decodes the source ([`stream`]); this thread keeps every sample in a
//! [`LiveCalibrator`], re-fits it on a clock (every [`REFIT_EVERY`], or three times as long as the
//! last fit took, so fitting takes at most a quarter of this thread), shows the verdict, and
//! stops when the latest fit's predicted error over the whole sphere is within the tolerance.
//! The calibration written is then `calibrate`'s, on exactly the samples that fit was judged on
//! (the samples `--record` keeps), so `magcal-cli calibrate RAW.csv` gives it again to the bit.

use std::collections::VecDeque;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};
use magcal_cli::log::stream::{self, Event, Found, Source};
use magcal_cli::log::{self, text};
use magcal_cli::output;
use magcal_core::live::{FIRST_FIT, LiveCalibrator};
use magcal_core::uncertainty::Turn;
use magcal_core::{Calibration, CoverageMap, Error, Options};

use crate::{FitArgs, Settings};

/// Options of `magcal-cli live`.
#[derive(clap::Args)]
pub struct LiveArgs {
    /// The readings: `-` (standard input, read until it ends) or a file still being written (text
    /// or MCAP, followed as it grows; an MCAP file until its footer). Text as calibrate reads it
    /// (x,y,z or named columns, the layout found in the first lines), or MotionCal's Raw:/Uni:
    /// lines.
    #[arg(required_unless_present = "serial", conflicts_with = "serial")]
    source: Option<PathBuf>,
    /// Read a serial port instead (8N1), e.g. /dev/ttyACM0: lines as for SOURCE.
    #[arg(long, value_name = "PORT")]
    serial: Option<PathBuf>,
    /// The serial port's speed, bits per second.
    #[arg(long, default_value_t = 115_200, requires = "serial")]
    baud: u32,
    /// Keep the raw readings the calibration was fitted to: RAW.csv (x,y,z, the units in the
    /// header) or RAW.mcap (JSON messages on /magnetometer/raw, the units in the channel's
    /// metadata); `magcal-cli calibrate RAW` with the same options gives the same calibration to
    /// the bit. Written also when the source fails or the calibration is refused or discarded.
    #[arg(long, value_name = "RAW.csv|RAW.mcap")]
    record: Option<PathBuf>,
    #[command(flatten)]
    fit: FitArgs,
}

/// The shortest time between two fits: 0.25 s.
const REFIT_EVERY: Duration = Duration::from_millis(250);
/// How often the terminal view is drawn: 5 times a second.
const DRAW_EVERY: Duration = Duration::from_millis(200);
/// The plain progress lines: at most one a second.
const PRINT_EVERY: Duration = Duration::from_secs(1);

/// Why the session ended.
enum Ending {
    /// The latest fit's predicted error is within the tolerance.
    Done,
    /// The source ended (standard input closed, an MCAP footer).
    SourceEnded,
    /// Stopped by a key, keeping the calibration (as `--force` would).
    Kept,
    /// Stopped by a key, writing no calibration.
    Discarded,
    /// Stopped by SIGINT or SIGTERM without a terminal to ask on: finished as if the source had
    /// ended.
    Interrupted,
    /// The source failed.
    Failed(anyhow::Error),
}

/// The samples so far and what is known of them.
struct Session {
    /// The stream's layout, once known.
    found: Option<Found>,
    /// The units: the stream's, or `--units`.
    units: Option<String>,
    /// Created once the layout (and so the units, which the tolerance may need) is known.
    calibrator: Option<LiveCalibrator>,
    /// When each sample arrived, ns since the Unix epoch: the log times of an MCAP record (kept
    /// only for one).
    arrived_ns: Option<Vec<i64>>,
    bad: usize,
    first_bad: Option<String>,
    started: Instant,
    /// (time, samples) a moment ago, for the rate.
    history: VecDeque<(Instant, usize)>,
    /// Calibrated directions of the samples, by the latest fit (the terminal view only).
    coverage: Option<CoverageMap>,
    /// Samples in `coverage`.
    covered: usize,
}

impl Session {
    fn samples(&self) -> &[[f64; 3]] {
        self.calibrator.as_ref().map_or(&[], |c| c.samples())
    }

    /// Samples a second, over the last two seconds.
    fn rate(&mut self) -> f64 {
        let now = Instant::now();
        let n = self.samples().len();
        self.history.push_back((now, n));
        while self.history.len() > 2 && now.duration_since(self.history[1].0) > Duration::from_secs(2) {
            self.history.pop_front();
        }
        let (t0, n0) = self.history[0];
        let dt = now.duration_since(t0).as_secs_f64();
        if dt > 0.0 { (n - n0) as f64 / dt } else { 0.0 }
    }

    /// What a bad one is: a line of text or an MCAP message.
    fn unit_of_input(&self) -> &'static str {
        match self.found.as_ref().and_then(|f| f.topic.as_ref()) {
            Some(_) => "messages",
            None => "lines",
        }
    }

    fn latest(&self) -> Option<Result<&Calibration, &Error>> {
        self.calibrator.as_ref()?.latest()
    }

    /// Adds the directions of the samples not yet in the coverage map, by the latest fit (all of
    /// them again after a new fit).
    fn update_coverage(&mut self, refitted: bool) {
        let Some(Ok(cal)) = self.calibrator.as_ref().and_then(|c| c.latest()) else { return };
        if refitted || self.coverage.is_none() {
            self.coverage = Some(CoverageMap::new());
            self.covered = 0;
        }
        let samples = self.calibrator.as_ref().expect("fitted").samples();
        let map = self.coverage.as_mut().expect("set above");
        for &s in &samples[self.covered..] {
            map.push(cal.apply(s));
        }
        self.covered = samples.len();
    }
}

pub fn run(args: &LiveArgs) -> Result<()> {
    if args.fit.select.salvage {
        bail!(
            "--salvage: live drops a line or record its source ends inside by itself: expected it with calibrate only"
        );
    }
    if let Some(r) = &args.record {
        record_format(r)?;
    }
    let source = match (&args.source, &args.serial) {
        (_, Some(path)) => Source::Serial { path: path.clone(), baud: args.baud },
        (Some(path), None) if path.as_os_str() == "-" => Source::Stdin,
        (Some(path), None) => {
            output::register_input(path);
            Source::File(path.clone())
        }
        (None, None) => bail!("no source: expected - (standard input), a file, or --serial PORT"),
    };
    let name = source.name();
    let terminal = !args.fit.quiet
        && std::io::stderr().is_terminal()
        && !(matches!(source, Source::Stdin) && std::io::stdin().is_terminal());
    output::stop_on_first_signal();
    let stop = Arc::new(AtomicBool::new(false));
    let (events, received) = mpsc::channel();
    stream::spawn(source, &args.fit.select.selection(false), stop.clone(), events);
    // A terminal that cannot be set up (no controlling terminal for the keys) gets the plain lines.
    let mut view = match terminal.then(Tui::open) {
        Some(Ok(tui)) => View::Terminal(Box::new(tui)),
        _ => View::Plain { quiet: args.fit.quiet },
    };
    let mut session = Session {
        found: None,
        units: None,
        calibrator: None,
        arrived_ns: args.record.as_deref().is_some_and(|r| record_format(r).unwrap_or(false)).then(Vec::new),
        bad: 0,
        first_bad: None,
        started: Instant::now(),
        history: VecDeque::new(),
        coverage: None,
        covered: 0,
    };
    let ending = watch(args, &name, &received, &mut session, &mut view);
    stop.store(true, Ordering::Relaxed);
    view.close();
    let ending = ending?;
    let n = session.samples().len();
    let recorded = match &args.record {
        Some(path) if n > 0 => {
            write_record(path, &session)?;
            format!(", kept in {}", path.display())
        }
        Some(_) => ", nothing to record".to_string(),
        None => String::new(),
    };
    let why = match ending {
        Ending::Failed(e) => bail!("{e:#}; {n} readings read before{recorded}"),
        Ending::Discarded => bail!("{name}: stopped by a key after {n} readings, no calibration written{recorded}"),
        Ending::Done => "the predicted error is within the tolerance",
        Ending::SourceEnded => "the source ended",
        Ending::Kept => "stopped by a key, the calibration kept",
        Ending::Interrupted => "interrupted",
    };
    if !args.fit.quiet {
        let _ = writeln!(
            std::io::stderr(),
            "magcal-cli live: {why} after {:.1} s and {n} readings{recorded}; {} bad {}{}",
            session.started.elapsed().as_secs_f64(),
            session.bad,
            session.unit_of_input(),
            session.first_bad.as_ref().map(|b| format!(" (the first: {b})")).unwrap_or_default()
        );
    }
    if n == 0 {
        bail!("{name}: no readings: expected lines of x, y, z or MotionCal's Raw: lines");
    }
    let found = session.found.clone().expect("samples come after the layout");
    let log = log::Log {
        samples: session.calibrator.take().expect("samples came").into_samples(),
        time_ns: None,
        declared_rate: None,
        units: session.units.clone(),
        columns: found.columns,
        topic: found.topic,
        frame_id: None,
        salvaged: None,
    };
    crate::calibrate_log(&args.fit, &name, &log, args.fit.force || matches!(ending, Ending::Kept))
}

/// Reads the events until the session ends.
fn watch(
    args: &LiveArgs,
    name: &str,
    received: &mpsc::Receiver<Event>,
    session: &mut Session,
    view: &mut View,
) -> Result<Ending> {
    let mut next_fit = Instant::now();
    let mut next_draw = Instant::now();
    let mut next_print = Instant::now();
    loop {
        let wait = next_draw.saturating_duration_since(Instant::now()).min(REFIT_EVERY);
        let mut event = received.recv_timeout(wait).ok();
        // Drain what has come, for at most one draw's time.
        let until = Instant::now() + DRAW_EVERY;
        while let Some(e) = event.take() {
            match e {
                Event::Layout(found) => begin(args, name, session, found)?,
                Event::Batch(batch) => {
                    let Some(c) = session.calibrator.as_mut() else { continue };
                    c.extend(&batch.samples);
                    if let Some(times) = session.arrived_ns.as_mut() {
                        let now = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i64);
                        times.resize(times.len() + batch.samples.len(), now);
                    }
                    session.bad += batch.bad;
                    if session.first_bad.is_none() {
                        session.first_bad = batch.first_bad;
                    }
                }
                Event::End => return Ok(Ending::SourceEnded),
                Event::Failed(e) => return Ok(Ending::Failed(e)),
            }
            if Instant::now() < until {
                event = received.try_recv().ok();
            }
        }
        let now = Instant::now();
        if let Some(c) = session.calibrator.as_mut()
            && c.samples().len() > c.fitted()
            && c.samples().len() >= FIRST_FIT
            && now >= next_fit
        {
            let _ = c.refit();
            let cost = now.elapsed();
            next_fit = Instant::now() + REFIT_EVERY.max(3 * cost);
            if c.done() {
                return Ok(Ending::Done);
            }
            if view.draws_coverage() {
                session.update_coverage(true);
            }
            if Instant::now() >= next_print {
                view.print(session, name);
                next_print = Instant::now() + PRINT_EVERY;
            }
        }
        if Instant::now() >= next_draw {
            if view.draws_coverage() {
                session.update_coverage(false);
            }
            view.draw(session, name, None)?;
            next_draw = Instant::now() + DRAW_EVERY;
        }
        if view.stop_key()? {
            // The verdict on everything so far, then the question.
            if let Some(c) = session.calibrator.as_mut()
                && c.samples().len() > c.fitted()
            {
                let _ = c.refit();
                session.update_coverage(true);
            }
            match view.ask(session, name)? {
                Some(true) => return Ok(Ending::Kept),
                Some(false) => return Ok(Ending::Discarded),
                None => {}
            }
        }
        if output::interrupted() {
            return Ok(Ending::Interrupted);
        }
    }
}

/// The layout is known: the units settle, and with them the options.
fn begin(args: &LiveArgs, name: &str, session: &mut Session, found: Found) -> Result<()> {
    let units = match (&found.units, &args.fit.select.units) {
        (Some(own), Some(declared)) if own != declared => bail!(
            "{name}: the stream says its units are {own}, --units says {declared}: expected --units only for a stream that does not say"
        ),
        (own, declared) => declared.clone().or(own.clone()),
    };
    let setup = crate::settings_for(&args.fit, name, units.as_deref(), None)?;
    // The network is trained once, at the end; the stop is judged by the ellipsoid fit.
    let options = match setup.settings {
        Settings::Geometric(o) => o,
        Settings::Network(n) => Options {
            field: n.field,
            window: n.window,
            skip_repeats: n.skip_repeats,
            min_coverage: n.min_coverage,
            tolerance: n.tolerance,
            reject_outliers: n.reject_outliers,
            ..Options::DEFAULT
        },
    };
    session.calibrator = Some(LiveCalibrator::new(options).with_context(|| name.to_string())?);
    session.units = units;
    session.found = Some(found);
    Ok(())
}

/// CSV or MCAP, by the record's extension.
fn record_format(path: &Path) -> Result<bool> {
    match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
        Some("csv") | Some("txt") => Ok(false),
        Some("mcap") => Ok(true),
        _ => bail!("--record {}: expected a file name ending in .csv or .mcap", path.display()),
    }
}

/// Topic of the readings in an MCAP record.
const RECORD_TOPIC: &str = "/magnetometer/raw";

/// Writes the session's readings, whole or not at all.
fn write_record(path: &Path, session: &Session) -> Result<()> {
    let samples = session.samples();
    if record_format(path)? {
        use std::collections::BTreeMap;
        let file = output::AtomicFile::create(path)?;
        let context = |e: mcap::McapError| anyhow::Error::new(e).context(format!("cannot write {}", path.display()));
        let mut w =
            mcap::Writer::with_options(file, mcap::WriteOptions::new().compression(Some(mcap::Compression::Zstd)))
                .map_err(context)?;
        let schema = w
            .add_schema(
                "magcal.RawMagnetometer",
                "jsonschema",
                br#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}}"#,
            )
            .map_err(context)?;
        let metadata: BTreeMap<String, String> =
            session.units.iter().map(|u| ("units".to_string(), u.clone())).collect();
        let channel = w.add_channel(schema, RECORD_TOPIC, "json", &metadata).map_err(context)?;
        let times = session.arrived_ns.as_deref().expect("kept for an MCAP record");
        for (i, (v, &t)) in samples.iter().zip(times).enumerate() {
            let message = serde_json::to_vec(&serde_json::json!({"x": v[0], "y": v[1], "z": v[2]}))?;
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: i as u32,
                log_time: t as u64,
                publish_time: t as u64,
            };
            w.write_to_known_channel(&header, &message).map_err(context)?;
        }
        w.finish().map_err(context)?;
        w.into_inner().commit()
    } else {
        let (header, kept) = text::header(session.units.as_deref());
        if !kept {
            let _ = writeln!(
                std::io::stderr(),
                "magcal-cli live: warning: {}: a header cannot say units {}: give --units {0} to calibrate it",
                path.display(),
                session.units.as_deref().unwrap_or_default()
            );
        }
        let mut out = csv::Writer::from_writer(output::AtomicFile::create(path)?);
        out.write_record(header.split(','))?;
        for v in samples {
            // Debug formatting is the shortest text that reads back as the same f64.
            out.write_record(v.map(|c| format!("{c:?}")))?;
        }
        out.into_inner().map_err(|e| e.into_error())?.commit()
    }
}

/// Where the session is shown.
enum View {
    /// Lines on stderr, at most one a second (none when quiet).
    Plain { quiet: bool },
    /// The terminal view on stderr.
    Terminal(Box<Tui>),
}

impl View {
    fn draws_coverage(&self) -> bool {
        matches!(self, View::Terminal(_))
    }

    fn print(&mut self, session: &mut Session, name: &str) {
        if let View::Plain { quiet: false } = self {
            let _ = writeln!(std::io::stderr(), "magcal-cli live: {}", Figures::of(session).line(name));
        }
    }

    fn draw(&mut self, session: &mut Session, name: &str, question: Option<&str>) -> Result<()> {
        match self {
            View::Terminal(t) => t.draw(session, name, question),
            View::Plain { .. } => Ok(()),
        }
    }

    /// Whether a stop key (q, Esc, Enter, Ctrl-C) has been pressed.
    fn stop_key(&mut self) -> Result<bool> {
        match self {
            View::Terminal(_) => Ok(matches!(Tui::key()?, Some(Key::Stop))),
            View::Plain { .. } => Ok(false),
        }
    }

    /// Asks whether to keep the calibration: `Some(keep)`, or `None` to go on.
    fn ask(&mut self, session: &mut Session, name: &str) -> Result<Option<bool>> {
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

    fn close(&mut self) {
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
    units: String,
}

impl Figures {
    fn of(session: &mut Session) -> Self {
        let rate = session.rate();
        let units = session.units.clone().unwrap_or_else(|| "units".into());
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
                        verdict.push(format!("predicted error {} {units}", sig3(u.rms)));
                        progress = q.tolerance.map(|t| t / u.rms);
                    }
                    Some(u) => verdict.push(format!(
                        "predicted error unknown: {}",
                        u.doubt.map(|d| d.to_string()).unwrap_or_default()
                    )),
                    None => verdict.push("predicted error unknown".into()),
                }
                if let Some(t) = q.tolerance {
                    verdict.push(format!("tolerance {} {units}", sig3(t)));
                }
                verdict.push(format!("|h| std {} -> {} {units}", sig3(q.before.std), sig3(q.after.std)));
                verdict.push(format!("field B {} {units}", sig3(cal.field)));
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
            units,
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
struct Tui {
    terminal: ratatui::Terminal<ratatui::backend::CrosstermBackend<std::io::Stderr>>,
    open: bool,
}

/// Each hemisphere's disc, in characters (two characters a square).
const DISC_COLS: usize = 21;
const DISC_ROWS: usize = 11;

impl Tui {
    fn open() -> Result<Self> {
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
                            Span::raw(format!("{t} -> {} {}", sig3(t.predicted_after), f.units)),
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
