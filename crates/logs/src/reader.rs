//! Streaming CSV telemetry reader: wide and long format, through a [`RobotMap`].
//!
//! # Formats
//! Comma-separated, one header line naming the columns, `#` starts a comment line, fields may
//! be quoted and are trimmed. Time is in the map's `[time]` column and unit.
//!
//! * **Wide**: one row per logger instant, one column per signal, named in the map (default
//!   `<joint>_<signal>`). An empty cell means "no sample of this signal in this row".
//!   Columns the map does not name are ignored (and listed in the counters).
//!   ```text
//!   time_s,FL_hip_load,FL_hip_position,FL_knee_load
//!   0.000,-1.20,-0.3000,2.00
//!   0.001,,-0.2998,
//!   ```
//! * **Long**: one row per sample, `time, joint, kind, value`; joint names are the map's,
//!   kinds are `load`, `position`, `goal` (configurable). Other columns are ignored.
//!   ```text
//!   time_s,joint,kind,value
//!   0.0100,LF_coxa,goal,0.1234
//!   0.0115,LF_coxa,load,-0.2110
//!   ```
//!
//! # Messy logs
//! Handled and counted in [`ReadCounters`]: `NaN`/`nan`/`inf`/`NA`/`N/A`/`null` cells (skipped),
//! empty cells, exact duplicate rows (the row repeated byte for byte: skipped), held repeats
//! (a signal's value equal to its previous one: kept or dropped as the map says), time going
//! back by at most `cleaning.max_backward_s` (row skipped), gaps longer than
//! `cleaning.gap_s` (counted, longest reported), rows whose time cell is NaN (skipped),
//! long-format rows naming an unknown joint or kind (skipped, names listed).
//!
//! Errors ([`LogError`], naming the file, line and column): a header lacking a column of the
//! map, a column named twice, a row with the wrong number of fields, a cell that is not a
//! number, an AX-12A register out of range, time going back by more than
//! `cleaning.max_backward_s`, an unreadable file.
//!
//! Memory is bounded: one record buffer is reused; nothing of the file is kept.

use std::collections::{BTreeSet, HashMap};
use std::io::Read;
use std::sync::Arc;

use serde::Serialize;

use crate::map::{Cleaning, Conversion, Format, HeldRepeats, RobotMap, Signal};

/// One sample read from the log, in SI units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reading {
    /// Time, s.
    pub time_s: f64,
    /// Joint index into [`RobotMap::joints`].
    pub joint: usize,
    /// Which signal.
    pub signal: Signal,
    /// Value: N·m for loads, rad for positions and goals.
    pub value: f64,
}

/// Names listed in the counters are capped at this many.
const MAX_NAMES: usize = 16;

/// What the reader saw and did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ReadCounters {
    /// The layout used (wide or long, after auto-detection).
    pub format: Option<Format>,
    /// Data rows read (comments excluded).
    pub rows: u64,
    /// Readings delivered.
    pub readings: u64,
    /// Empty cells of mapped columns (wide: no sample in that row).
    pub empty_cells: u64,
    /// NaN, infinite or missing-value cells (skipped).
    pub nan_cells: u64,
    /// Rows repeating the previous row byte for byte (skipped).
    pub duplicate_rows: u64,
    /// Values equal to the previous value of the same signal.
    pub held_repeats: u64,
    /// Of those, dropped (`cleaning.held_repeats = "drop"`).
    pub held_repeats_dropped: u64,
    /// Rows whose time went back (by at most `max_backward_s`), skipped.
    pub time_backwards_rows: u64,
    /// Rows whose time cell is NaN or empty, skipped.
    pub bad_time_rows: u64,
    /// Intervals between consecutive rows longer than `cleaning.gap_s`.
    pub gaps: u64,
    /// Longest interval between consecutive rows, s.
    pub longest_gap_s: f64,
    /// First and last time, s.
    pub first_time_s: Option<f64>,
    /// Last (largest) time, s.
    pub last_time_s: Option<f64>,
    /// Long format: rows naming a joint the map does not have (skipped).
    pub unknown_joint_rows: u64,
    /// Long format: rows with a kind the map does not know (skipped).
    pub unknown_kind_rows: u64,
    /// Long format: rows naming a signal the joint does not have in the map (skipped).
    pub unmapped_signal_rows: u64,
    /// Unknown joint names and kinds seen (up to 16 each).
    pub unknown_names: BTreeSet<String>,
    /// Header columns the map does not use.
    pub ignored_columns: Vec<String>,
}

/// Where in the file.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Location {
    /// File name as given.
    pub file: String,
    /// 1-based line.
    pub line: u64,
    /// 1-based column number and its header name, when one cell is at fault.
    pub column: Option<(usize, String)>,
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}", self.file, self.line)?;
        if let Some((n, name)) = &self.column {
            write!(f, ": column {n} ({name})")?;
        }
        Ok(())
    }
}

/// The CSV reader's error behind [`LogErrorKind::Io`]: shared, so a [`LogError`] stays
/// `Clone`; equal only to itself; serialised as its message.
#[derive(Clone, Debug)]
pub struct ReadFailure(pub Arc<csv::Error>);

impl PartialEq for ReadFailure {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}

impl Serialize for ReadFailure {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(&self.0)
    }
}

/// What is wrong.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum LogErrorKind {
    /// Reading failed (the error's source says how).
    Io(ReadFailure),
    /// The file has no header line.
    NoHeader,
    /// The header lacks columns the map names.
    MissingColumns(Vec<String>),
    /// A column name appears twice in the header.
    DuplicateColumn,
    /// A row has a different number of fields from the header.
    FieldCount {
        /// Header fields.
        expected: usize,
        /// This row's fields.
        found: usize,
    },
    /// A cell is not a number.
    NotANumber(String),
    /// A number not valid for its unit (e.g. an AX-12A register out of range).
    InvalidRaw {
        /// The cell.
        text: String,
        /// The unit.
        unit: String,
    },
    /// Time went back by more than `cleaning.max_backward_s`.
    TimeBackwards {
        /// This row's time, s.
        time_s: f64,
        /// The latest time before it, s.
        previous_s: f64,
    },
}

/// A log that cannot be read, with the place at fault.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LogError {
    /// File, line, column.
    pub at: Location,
    /// What.
    pub kind: LogErrorKind,
}

impl std::fmt::Display for LogError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.at, describe(&self.kind))
    }
}

impl std::error::Error for LogError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match &self.kind {
            LogErrorKind::Io(e) => Some(&*e.0),
            _ => None,
        }
    }
}

fn describe(k: &LogErrorKind) -> String {
    match k {
        LogErrorKind::Io(_) => "cannot read".into(),
        LogErrorKind::NoHeader => "no header line".into(),
        LogErrorKind::MissingColumns(c) => format!(
            "header does not match the map: no column {}",
            c.iter()
                .map(|c| format!("{c:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        LogErrorKind::DuplicateColumn => "column name appears twice in the header".into(),
        LogErrorKind::FieldCount { expected, found } => {
            format!("{found} fields, the header has {expected}")
        }
        LogErrorKind::NotANumber(t) => format!("{t:?} is not a number"),
        LogErrorKind::InvalidRaw { text, unit } => format!("{text:?} is not a valid {unit} value"),
        LogErrorKind::TimeBackwards { time_s, previous_s } => format!(
            "time goes back from {previous_s} s to {time_s} s (more than cleaning.max_backward_s)"
        ),
    }
}

struct WideColumn {
    col: usize,
    slot: usize,
    joint: usize,
    signal: Signal,
    conversion: Conversion,
    unit: String,
}

enum Layout {
    Wide {
        time: usize,
        columns: Vec<WideColumn>,
    },
    Long {
        time: usize,
        joint: usize,
        kind: usize,
        value: usize,
        joints: HashMap<Vec<u8>, usize>,
    },
}

/// The streaming reader. Create with [`CsvLog::new`], then call [`CsvLog::next_row`] until it
/// returns `false`.
pub struct CsvLog<R: Read> {
    file: String,
    map: RobotMap,
    rdr: csv::Reader<LineCap<R>>,
    header: Vec<String>,
    layout: Layout,
    record: csv::ByteRecord,
    previous: csv::ByteRecord,
    /// Last value and last delivery time per (joint, signal), for held repeats.
    last_value: Vec<(f64, f64)>,
    last_time: Option<f64>,
    counters: ReadCounters,
}

/// The longest line a log may have, bytes (a line of a 1 kHz log with hundreds of columns is
/// a few kilobytes); a longer one is an error rather than a buffer that grows until memory
/// runs out.
pub const MAX_LINE_BYTES: usize = 1 << 20;

/// A reader that fails once a line grows longer than its cap: the CSV reader buffers a whole
/// record, so without it a file with no newline would be read into memory entire.
pub struct LineCap<R> {
    inner: R,
    cap: usize,
    run: usize,
    line: u64,
}

impl<R> LineCap<R> {
    /// `inner`, failing on a line longer than `cap` bytes.
    pub fn new(inner: R, cap: usize) -> Self {
        LineCap {
            inner,
            cap,
            run: 0,
            line: 1,
        }
    }
}

impl<R: Read> Read for LineCap<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        let chunk = &buf[..n];
        // Reads are far shorter than the cap, so a line over it spans reads: counting the
        // bytes since the last line end is enough. A lone CR ends a line too, as it does for
        // the CSV reader.
        match chunk.iter().rposition(|&b| b == b'\n' || b == b'\r') {
            Some(last) => {
                self.line += chunk.iter().filter(|&&b| b == b'\n').count() as u64;
                self.run = n - last - 1;
            }
            None => self.run += n,
        }
        if self.run > self.cap {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("line {} is longer than {} bytes", self.line, self.cap),
            ));
        }
        Ok(n)
    }
}

/// Values that mean "missing".
fn is_missing_marker(t: &str) -> bool {
    matches!(
        t,
        "NA" | "N/A" | "n/a" | "na" | "null" | "NULL" | "None" | "-" | "?"
    )
}

impl<R: Read> CsvLog<R> {
    /// Read the header and check it against the map. `file` names the source in errors.
    pub fn new(input: R, file: &str, map: &RobotMap) -> Result<Self, LogError> {
        let mut rdr = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            // Comment lines are skipped here, not by the csv crate, whose line numbers
            // would then leave them out.
            .comment(None)
            .trim(csv::Trim::All)
            .from_reader(LineCap::new(input, MAX_LINE_BYTES));
        let mut head = csv::ByteRecord::new();
        let at = |line: u64, column: Option<(usize, String)>| Location {
            file: file.to_string(),
            line,
            column,
        };
        let got = loop {
            let got = rdr.read_byte_record(&mut head).map_err(|e| LogError {
                at: at(line_of_error(&e, &rdr), None),
                kind: LogErrorKind::Io(ReadFailure(Arc::new(e))),
            })?;
            if !(got && (is_comment(&head) || is_blank(&head))) {
                break got;
            }
        };
        if !got {
            return Err(LogError {
                at: at(1, None),
                kind: LogErrorKind::NoHeader,
            });
        }
        let head_line = head.position().map_or(1, |p| p.line());
        let header: Vec<String> = head
            .iter()
            .map(|f| String::from_utf8_lossy(f).into_owned())
            .collect();
        let mut index: HashMap<&str, usize> = HashMap::new();
        for (i, h) in header.iter().enumerate() {
            if index.insert(h.as_str(), i).is_some() {
                return Err(LogError {
                    at: at(head_line, Some((i + 1, h.clone()))),
                    kind: LogErrorKind::DuplicateColumn,
                });
            }
        }
        let l = &map.long;
        let has_long = [&l.joint_column, &l.kind_column, &l.value_column]
            .iter()
            .all(|c| index.contains_key(c.as_str()));
        let format = match map.format {
            Format::Auto if has_long => Format::Long,
            Format::Auto => Format::Wide,
            f => f,
        };
        let mut missing = Vec::new();
        let mut need = |name: &str| -> usize {
            match index.get(name) {
                Some(&i) => i,
                None => {
                    missing.push(name.to_string());
                    usize::MAX
                }
            }
        };
        let time = need(&map.time_column);
        let layout = match format {
            Format::Long => {
                let joint = need(&l.joint_column);
                let kind = need(&l.kind_column);
                let value = need(&l.value_column);
                let joints = map
                    .joints
                    .iter()
                    .enumerate()
                    .map(|(i, j)| (j.name.as_bytes().to_vec(), i))
                    .collect();
                Layout::Long {
                    time,
                    joint,
                    kind,
                    value,
                    joints,
                }
            }
            _ => {
                let mut columns = Vec::new();
                for (ji, j) in map.joints.iter().enumerate() {
                    for sig in Signal::ALL {
                        if let Some(s) = &j.signals[sig.index()] {
                            let col = need(&s.column);
                            columns.push(WideColumn {
                                col,
                                slot: ji * Signal::COUNT + sig.index(),
                                joint: ji,
                                signal: sig,
                                conversion: s.conversion,
                                unit: s.unit.clone(),
                            });
                        }
                    }
                }
                Layout::Wide { time, columns }
            }
        };
        if !missing.is_empty() {
            return Err(LogError {
                at: at(head_line, None),
                kind: LogErrorKind::MissingColumns(missing),
            });
        }
        let used: Vec<usize> = match &layout {
            Layout::Wide { time, columns } => std::iter::once(*time)
                .chain(columns.iter().map(|c| c.col))
                .collect(),
            Layout::Long {
                time,
                joint,
                kind,
                value,
                ..
            } => vec![*time, *joint, *kind, *value],
        };
        let counters = ReadCounters {
            format: Some(format),
            ignored_columns: header
                .iter()
                .enumerate()
                .filter(|(i, _)| !used.contains(i))
                .map(|(_, h)| h.clone())
                .collect(),
            ..ReadCounters::default()
        };
        Ok(Self {
            file: file.to_string(),
            last_value: vec![(f64::NAN, f64::NEG_INFINITY); map.joints.len() * Signal::COUNT],
            map: map.clone(),
            rdr,
            header,
            layout,
            record: csv::ByteRecord::new(),
            previous: csv::ByteRecord::new(),
            last_time: None,
            counters,
        })
    }

    /// The counters so far.
    pub fn counters(&self) -> &ReadCounters {
        &self.counters
    }

    /// The header's column names.
    pub fn header(&self) -> &[String] {
        &self.header
    }

    /// Read the next data row; its readings replace the contents of `out` (possibly none).
    /// `Ok(false)` at the end of the file.
    pub fn next_row(&mut self, out: &mut Vec<Reading>) -> Result<bool, LogError> {
        out.clear();
        loop {
            std::mem::swap(&mut self.record, &mut self.previous);
            let got = self
                .rdr
                .read_byte_record(&mut self.record)
                .map_err(|e| LogError {
                    at: self.loc(line_of_error(&e, &self.rdr), None),
                    kind: LogErrorKind::Io(ReadFailure(Arc::new(e))),
                })?;
            if !got {
                return Ok(false);
            }
            // A comment, or an empty line (one empty field): not a row.
            if is_comment(&self.record) || is_blank(&self.record) {
                std::mem::swap(&mut self.record, &mut self.previous);
                continue;
            }
            self.counters.rows += 1;
            if self.record.len() != self.header.len() {
                let line = self.line();
                let found = self.record.len();
                let col = found.min(self.header.len());
                let name = self.header.get(col).cloned().unwrap_or_default();
                return Err(LogError {
                    at: self.loc(line, Some((col + 1, name))),
                    kind: LogErrorKind::FieldCount {
                        expected: self.header.len(),
                        found,
                    },
                });
            }
            if self.counters.rows > 1 && self.record == self.previous {
                self.counters.duplicate_rows += 1;
                continue;
            }
            if self.row(out)? {
                self.counters.readings += out.len() as u64;
                return Ok(true);
            }
        }
    }

    fn line(&self) -> u64 {
        self.record.position().map_or(0, |p| p.line())
    }

    fn loc(&self, line: u64, column: Option<(usize, String)>) -> Location {
        Location {
            file: self.file.clone(),
            line,
            column,
        }
    }

    fn cell_error(&self, col: usize, kind: LogErrorKind) -> LogError {
        let name = self.header.get(col).cloned().unwrap_or_default();
        LogError {
            at: self.loc(self.line(), Some((col + 1, name))),
            kind,
        }
    }

    /// Parse a cell: `Ok(None)` for empty or missing-value cells (counted).
    fn number(&mut self, col: usize) -> Result<Option<f64>, LogError> {
        let bytes = &self.record[col];
        if bytes.is_empty() {
            self.counters.empty_cells += 1;
            return Ok(None);
        }
        let text = std::str::from_utf8(bytes).ok();
        let parsed = text.and_then(|t| t.parse::<f64>().ok());
        match (text, parsed) {
            (_, Some(v)) if v.is_finite() => Ok(Some(v)),
            (_, Some(_)) => {
                self.counters.nan_cells += 1;
                Ok(None)
            }
            (Some(t), None) if is_missing_marker(t) => {
                self.counters.nan_cells += 1;
                Ok(None)
            }
            _ => {
                let text = String::from_utf8_lossy(bytes).into_owned();
                Err(self.cell_error(col, LogErrorKind::NotANumber(text)))
            }
        }
    }

    /// Time checks; `Ok(None)` when the row is to be skipped.
    fn time(&mut self, col: usize) -> Result<Option<f64>, LogError> {
        let Some(raw) = self.number(col)? else {
            self.counters.bad_time_rows += 1;
            return Ok(None);
        };
        let t = raw * self.map.time_factor_s;
        match step_time(
            &mut self.last_time,
            t,
            &self.map.cleaning,
            &mut self.counters,
        ) {
            Ok(true) => Ok(Some(t)),
            Ok(false) => Ok(None),
            Err(previous_s) => Err(self.cell_error(
                col,
                LogErrorKind::TimeBackwards {
                    time_s: t,
                    previous_s,
                },
            )),
        }
    }

    /// Held-repeat filter: whether to deliver `value` of `slot` at `time_s`.
    fn keep(&mut self, slot: usize, time_s: f64, value: f64) -> bool {
        held_repeat(
            &mut self.last_value[slot],
            &self.map.cleaning,
            &mut self.counters,
            time_s,
            value,
        )
    }

    fn convert(
        &self,
        col: usize,
        conversion: &Conversion,
        raw: f64,
        unit: &str,
    ) -> Result<f64, LogError> {
        conversion.apply(raw).ok_or_else(|| {
            let text = String::from_utf8_lossy(&self.record[col]).into_owned();
            self.cell_error(
                col,
                LogErrorKind::InvalidRaw {
                    text,
                    unit: unit.to_string(),
                },
            )
        })
    }

    /// Decode the current record; `Ok(false)` if the row is skipped.
    fn row(&mut self, out: &mut Vec<Reading>) -> Result<bool, LogError> {
        // The layout is borrowed while the counters change: take it out for the row.
        let layout = std::mem::replace(
            &mut self.layout,
            Layout::Wide {
                time: 0,
                columns: Vec::new(),
            },
        );
        let r = self.decode(&layout, out);
        self.layout = layout;
        r
    }

    fn decode(&mut self, layout: &Layout, out: &mut Vec<Reading>) -> Result<bool, LogError> {
        match layout {
            Layout::Wide { time, columns } => {
                let Some(t) = self.time(*time)? else {
                    return Ok(false);
                };
                for c in columns {
                    let Some(raw) = self.number(c.col)? else {
                        continue;
                    };
                    let value = self.convert(c.col, &c.conversion, raw, &c.unit)?;
                    if self.keep(c.slot, t, value) {
                        out.push(Reading {
                            time_s: t,
                            joint: c.joint,
                            signal: c.signal,
                            value,
                        });
                    }
                }
                Ok(true)
            }
            Layout::Long {
                time,
                joint,
                kind,
                value,
                joints,
            } => {
                let Some(t) = self.time(*time)? else {
                    return Ok(false);
                };
                let Some(&ji) = joints.get(&self.record[*joint]) else {
                    self.counters.unknown_joint_rows += 1;
                    self.note_name(*joint);
                    return Ok(false);
                };
                let kind_text = String::from_utf8_lossy(&self.record[*kind]);
                let Some(sig) = self.map.long.signal_of(&kind_text) else {
                    self.counters.unknown_kind_rows += 1;
                    self.note_name(*kind);
                    return Ok(false);
                };
                let Some(s) = &self.map.joints[ji].signals[sig.index()] else {
                    self.counters.unmapped_signal_rows += 1;
                    return Ok(false);
                };
                let (conversion, unit) = (s.conversion, s.unit.clone());
                let Some(raw) = self.number(*value)? else {
                    return Ok(false);
                };
                let v = self.convert(*value, &conversion, raw, &unit)?;
                if self.keep(ji * Signal::COUNT + sig.index(), t, v) {
                    out.push(Reading {
                        time_s: t,
                        joint: ji,
                        signal: sig,
                        value: v,
                    });
                }
                Ok(true)
            }
        }
    }

    fn note_name(&mut self, col: usize) {
        let n = String::from_utf8_lossy(&self.record[col]).into_owned();
        self.counters.note_unknown_name(&n);
    }
}

/// The time order of a log's rows (`last`: the latest time accepted): `Ok(true)` to use a
/// row at `t`, `Ok(false)` to skip it (time went back by at most `max_backward_s`; counted),
/// `Err(previous)` when time went back further. Counts gaps over `gap_s` and the longest.
pub(crate) fn step_time(
    last: &mut Option<f64>,
    t: f64,
    c: &Cleaning,
    counters: &mut ReadCounters,
) -> Result<bool, f64> {
    if let Some(previous) = *last {
        if t < previous {
            if previous - t > c.max_backward_s {
                return Err(previous);
            }
            counters.time_backwards_rows += 1;
            return Ok(false);
        }
        let dt = t - previous;
        if dt > c.gap_s {
            counters.gaps += 1;
        }
        counters.longest_gap_s = counters.longest_gap_s.max(dt);
    }
    *last = Some(t);
    // A bag's topics each keep their own clock (`last`): the log's span is over all of them.
    counters.first_time_s = Some(counters.first_time_s.map_or(t, |f| f.min(t)));
    counters.last_time_s = Some(counters.last_time_s.map_or(t, |l| l.max(t)));
    Ok(true)
}

/// The held-repeat filter of one signal (`last`: its last delivered value and time): whether
/// to deliver `value` at `time_s`, counting repeats and drops (the map's `[cleaning]`).
pub(crate) fn held_repeat(
    last: &mut (f64, f64),
    c: &Cleaning,
    counters: &mut ReadCounters,
    time_s: f64,
    value: f64,
) -> bool {
    let (previous, delivered) = *last;
    if previous == value {
        counters.held_repeats += 1;
        let copy = c.hold_s.is_none_or(|h| time_s - delivered < h);
        if c.held_repeats == HeldRepeats::Drop && copy {
            counters.held_repeats_dropped += 1;
            return false;
        }
    }
    *last = (value, time_s);
    true
}

impl ReadCounters {
    /// List an unknown joint or kind name (at most 16 are kept).
    pub fn note_unknown_name(&mut self, name: &str) {
        if self.unknown_names.len() < MAX_NAMES {
            self.unknown_names.insert(name.to_string());
        }
    }
}

/// A line whose first field starts with `#`.
fn is_comment(r: &csv::ByteRecord) -> bool {
    r.get(0).is_some_and(|f| f.first() == Some(&b'#'))
}

/// An empty line (one empty field).
fn is_blank(r: &csv::ByteRecord) -> bool {
    r.len() == 1 && r[0].is_empty()
}

/// The line an error of the CSV reader is on: its own position, or (an I/O error, such as a
/// line over [`MAX_LINE_BYTES`]) the line the reader had reached.
fn line_of_error<R: Read>(e: &csv::Error, rdr: &csv::Reader<R>) -> u64 {
    e.position().map_or(rdr.position().line(), |p| p.line())
}
