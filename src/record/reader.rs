//! Reading a log back, record by record, tolerating a cut-off tail.
//!
//! Every length is checked against the format's own limits before anything is allocated, and a
//! record body is read into memory only as far as the file really has bytes. A damaged record
//! (a bad CRC, or a length of 0 or beyond [`MAX_RECORD_LEN`]) ends the log quietly when nothing
//! but zero bytes follows it: that is how a log cut short by power loss looks (a short file, or
//! a tail of zero-filled blocks). Followed by anything else it is corruption in the middle of
//! the log, an error that names its byte offset.

use std::fs::File;
use std::io::{self, BufReader, Read};
use std::path::{Path, PathBuf};

use crate::stream::read_full;

use super::format::{
    BodyError, CYCLE_FIXED_LEN, CycleLog, KIND_HOLD, KIND_SETTINGS, MAGIC, MAX_FRAME_BYTES,
    OLDEST_READABLE_VERSION, VERSION, decode_cycle_of_version, decode_hold, decode_settings,
};

/// One record of a log.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Record<'a> {
    Cycle(CycleLog<'a>),
    /// A live-tuning change applied in cycle `cycle`: the overlay of every key tuned so far.
    Settings {
        cycle: u64,
        overlay: &'a str,
    },
    /// From cycle `cycle` on the wheels are held stopped (or released, `held == false`).
    Hold {
        cycle: u64,
        held: bool,
    },
}

/// Longest configuration text a header may carry.
pub const MAX_CONFIG_TEXT: usize = 1 << 20;
/// Longest record body: a cycle with the largest frame the format allows.
pub const MAX_RECORD_LEN: usize = CYCLE_FIXED_LEN + MAX_FRAME_BYTES;

/// Why a log cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error("{path}: not a ducklane log (magic {found:?})")]
    NotALog { path: PathBuf, found: String },
    #[error(
        "{path}: log format version {found}; this ducklane reads versions \
         {OLDEST_READABLE_VERSION} to {VERSION}"
    )]
    Version { path: PathBuf, found: u32 },
    #[error("{path}: the configuration text in the header is not UTF-8")]
    ConfigText { path: PathBuf },
    #[error(
        "{path}: the header's configuration text claims {found} bytes; at most {MAX_CONFIG_TEXT}"
    )]
    ConfigLength { path: PathBuf, found: u64 },
    #[error(
        "{path}: record {index} at byte {offset} is damaged ({what}) and more data follows: the log is corrupt in the middle"
    )]
    Corrupt {
        path: PathBuf,
        index: u64,
        offset: u64,
        what: String,
    },
    #[error("{path}: record {index} at byte {offset}: {source}")]
    Body {
        path: PathBuf,
        index: u64,
        offset: u64,
        source: BodyError,
    },
}

/// Where a log stopped being readable, if it was cut short.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Truncation {
    /// Byte offset of the first incomplete or damaged record.
    pub offset: u64,
    /// Whole records read before it.
    pub records: u64,
}

/// Reads the records of a log in order.
pub struct LogReader {
    input: BufReader<File>,
    path: PathBuf,
    config_text: String,
    /// The log's format version.
    version: u32,
    body: Vec<u8>,
    offset: u64,
    index: u64,
    truncated: Option<Truncation>,
}

impl LogReader {
    pub fn open(path: &Path) -> Result<LogReader, LogError> {
        let io = |source| LogError::Io {
            path: path.to_path_buf(),
            source,
        };
        let mut input = BufReader::with_capacity(1 << 20, File::open(path).map_err(io)?);
        let mut head = [0u8; 16];
        let got = read_full(&mut input, &mut head).map_err(io)?;
        if got < 16 || head[0..8] != MAGIC {
            return Err(LogError::NotALog {
                path: path.to_path_buf(),
                found: String::from_utf8_lossy(&head[..got.min(8)]).into_owned(),
            });
        }
        let version = u32::from_le_bytes(head[8..12].try_into().expect("4 bytes"));
        if !(OLDEST_READABLE_VERSION..=VERSION).contains(&version) {
            return Err(LogError::Version {
                path: path.to_path_buf(),
                found: version,
            });
        }
        let n = u32::from_le_bytes(head[12..16].try_into().expect("4 bytes")) as usize;
        if n > MAX_CONFIG_TEXT {
            return Err(LogError::ConfigLength {
                path: path.to_path_buf(),
                found: n as u64,
            });
        }
        let mut text = vec![0u8; n];
        if read_full(&mut input, &mut text).map_err(io)? < n {
            return Err(LogError::NotALog {
                path: path.to_path_buf(),
                found: "a header cut short".into(),
            });
        }
        let config_text = String::from_utf8(text).map_err(|_| LogError::ConfigText {
            path: path.to_path_buf(),
        })?;
        Ok(LogReader {
            input,
            path: path.to_path_buf(),
            config_text,
            version,
            body: Vec::new(),
            offset: 16 + n as u64,
            index: 0,
            truncated: None,
        })
    }

    /// The configuration overrides the recorded run used (empty = defaults).
    pub fn config_text(&self) -> &str {
        &self.config_text
    }

    /// The next whole record, or `Ok(None)` at the end of the log. A record cut short, or a
    /// damaged one followed only by zeros, ends the log there (see [`LogReader::truncated`]); a
    /// damaged record followed by more data is [`LogError::Corrupt`].
    pub fn next_cycle(&mut self) -> Result<Option<CycleLog<'_>>, LogError> {
        loop {
            let Some(at) = self.read_body()? else {
                return Ok(None);
            };
            if ![KIND_SETTINGS, KIND_HOLD].contains(&self.body[0]) {
                return self.decode_cycle(at).map(Some);
            }
        }
    }

    /// The next whole record of any kind (see [`LogReader::next_cycle`] for the end).
    pub fn next_record(&mut self) -> Result<Option<Record<'_>>, LogError> {
        let Some((index, offset)) = self.read_body()? else {
            return Ok(None);
        };
        let record = match self.body[0] {
            KIND_SETTINGS => decode_settings(&self.body)
                .map(|(cycle, overlay)| Record::Settings { cycle, overlay }),
            KIND_HOLD => decode_hold(&self.body).map(|(cycle, held)| Record::Hold { cycle, held }),
            _ => {
                return self
                    .decode_cycle((index, offset))
                    .map(|c| Some(Record::Cycle(c)));
            }
        };
        record.map(Some).map_err(|source| LogError::Body {
            path: self.path.clone(),
            index,
            offset,
            source,
        })
    }

    fn decode_cycle(&self, (index, offset): (u64, u64)) -> Result<CycleLog<'_>, LogError> {
        decode_cycle_of_version(&self.body, self.version).map_err(|source| LogError::Body {
            path: self.path.clone(),
            index,
            offset,
            source,
        })
    }

    /// Read the next whole record's body into `self.body`; its (index, byte offset), or `None`
    /// at the end.
    fn read_body(&mut self) -> Result<Option<(u64, u64)>, LogError> {
        if self.truncated.is_some() {
            return Ok(None);
        }
        let io = |source| LogError::Io {
            path: self.path.clone(),
            source,
        };
        let mut head = [0u8; 8];
        let got = read_full(&mut self.input, &mut head).map_err(io)?;
        if got == 0 {
            return Ok(None);
        }
        let len = u32::from_le_bytes(head[0..4].try_into().expect("4 bytes")) as usize;
        let crc = u32::from_le_bytes(head[4..8].try_into().expect("4 bytes"));
        let cut = Truncation {
            offset: self.offset,
            records: self.index,
        };
        if got < 8 {
            self.truncated = Some(cut);
            return Ok(None);
        }
        let damage = if len == 0 || len > MAX_RECORD_LEN {
            Some(format!(
                "length {len}; a record has 1..={MAX_RECORD_LEN} bytes"
            ))
        } else {
            self.body.clear();
            let got = (&mut self.input)
                .take(len as u64)
                .read_to_end(&mut self.body)
                .map_err(io)?;
            if got < len {
                self.truncated = Some(cut);
                return Ok(None);
            }
            (crc32fast::hash(&self.body) != crc).then(|| "CRC mismatch".to_string())
        };
        if let Some(what) = damage {
            let rest_is_zero = rest_is_zero(&mut self.input).map_err(|source| LogError::Io {
                path: self.path.clone(),
                source,
            })?;
            if rest_is_zero {
                self.truncated = Some(cut);
                return Ok(None);
            }
            return Err(LogError::Corrupt {
                path: self.path.clone(),
                index: self.index,
                offset: self.offset,
                what,
            });
        }
        let (index, offset) = (self.index, self.offset);
        self.index += 1;
        self.offset += 8 + len as u64;
        Ok(Some((index, offset)))
    }

    /// Bytes of the log read so far: the header and every whole record returned (for progress).
    pub fn offset(&self) -> u64 {
        self.offset
    }

    /// Where the log was cut short, once reading has reached that point.
    pub fn truncated(&self) -> Option<Truncation> {
        self.truncated
    }
}

/// Whether everything left in `input` is zero bytes (or nothing). Reads it through.
fn rest_is_zero(input: &mut impl Read) -> io::Result<bool> {
    let mut chunk = [0u8; 1 << 16];
    loop {
        match input.read(&mut chunk)? {
            0 => return Ok(true),
            n if chunk[..n].iter().any(|&b| b != 0) => return Ok(false),
            _ => {}
        }
    }
}
