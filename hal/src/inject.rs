//! Fault injection for tests: makes one of the device threads (capture, encoders) panic inside
//! its own body after a count of its work items, so that a test on a real kernel can show that a
//! panic on that thread stops the wheels as a panic on any other does (the process-wide panic
//! hook latches the emergency stop). Those two threads talk to kernel devices only, so nothing a
//! test controls could make them fail otherwise.
//!
//! Armed only by the environment variable [`VARIABLE`] = `THREAD:N`, read when the thread starts
//! (never in its loop): THREAD is `capture` (panics on the N-th frame it publishes) or `encoders`
//! (on the N-th edge it counts). Unarmed, a thread's [`Injected::count`] is one branch.

use std::fmt;

/// The environment variable that arms an injected panic.
pub const VARIABLE: &str = "DUCKLANE_INJECT_PANIC";

/// A device thread that can be made to panic.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Helper {
    Capture,
    Encoders,
}

impl Helper {
    const ALL: [Helper; 2] = [Helper::Capture, Helper::Encoders];

    fn name(self) -> &'static str {
        match self {
            Helper::Capture => "capture",
            Helper::Encoders => "encoders",
        }
    }

    fn work_item(self) -> &'static str {
        match self {
            Helper::Capture => "frames published",
            Helper::Encoders => "edges counted",
        }
    }
}

/// A parsed `THREAD:N`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Injection {
    pub helper: Helper,
    pub after: u64,
}

/// Why a value of [`VARIABLE`] is refused.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BadInjection(String);

impl fmt::Display for BadInjection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{VARIABLE}={:?}: expected THREAD:N with THREAD \"capture\" or \"encoders\" and N \
             a count of at least 1",
            self.0
        )
    }
}

impl std::error::Error for BadInjection {}

/// Parse `THREAD:N`.
pub fn parse(spec: &str) -> Result<Injection, BadInjection> {
    let bad = || BadInjection(spec.to_owned());
    let (name, count) = spec.split_once(':').ok_or_else(bad)?;
    let helper = Helper::ALL
        .into_iter()
        .find(|h| h.name() == name)
        .ok_or_else(bad)?;
    let after = count
        .parse::<u64>()
        .ok()
        .filter(|&n| n > 0)
        .ok_or_else(bad)?;
    Ok(Injection { helper, after })
}

/// The injection the environment asks for, if any; an error names a malformed value. The
/// binary checks this at start-up, so that a typo is refused rather than silently ignored.
pub fn from_environment() -> Result<Option<Injection>, BadInjection> {
    match std::env::var(VARIABLE) {
        Ok(spec) => parse(&spec).map(Some),
        Err(std::env::VarError::NotPresent) => Ok(None),
        Err(std::env::VarError::NotUnicode(s)) => Err(BadInjection(s.to_string_lossy().into())),
    }
}

/// A device thread's count towards its injected panic (or nothing, unarmed).
#[derive(Debug)]
pub struct Injected {
    armed: Option<Injection>,
    seen: u64,
}

impl Injected {
    /// What the environment arms for `helper`; call once when the thread starts.
    pub fn for_thread(helper: Helper) -> Injected {
        Injected::new(from_environment().ok().flatten(), helper)
    }

    fn new(injection: Option<Injection>, helper: Helper) -> Injected {
        Injected {
            armed: injection.filter(|i| i.helper == helper),
            seen: 0,
        }
    }

    /// Count one work item; panics on the N-th.
    pub fn count(&mut self) {
        if let Some(i) = self.armed {
            self.seen += 1;
            if self.seen == i.after {
                panic!(
                    "injected panic ({VARIABLE}) on the {} thread after {} {}",
                    i.helper.name(),
                    i.after,
                    i.helper.work_item()
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_a_thread_and_a_count_and_names_a_bad_value() {
        assert_eq!(
            parse("encoders:5"),
            Ok(Injection {
                helper: Helper::Encoders,
                after: 5
            })
        );
        for bad in [
            "encoders",
            "encoders:0",
            "encoders:-1",
            "loop:3",
            "capture:x",
            "",
        ] {
            let e = parse(bad).unwrap_err().to_string();
            assert!(e.contains(&format!("{bad:?}")), "{e}");
        }
    }

    #[test]
    fn panics_on_the_nth_item_of_the_armed_thread_only() {
        let armed = Some(parse("capture:3").unwrap());
        let mut other = Injected::new(armed, Helper::Encoders);
        for _ in 0..10 {
            other.count();
        }
        let mut capture = Injected::new(armed, Helper::Capture);
        capture.count();
        capture.count();
        let third = std::panic::catch_unwind(move || capture.count());
        let message = third.unwrap_err();
        let text = message.downcast_ref::<String>().unwrap();
        assert!(
            text.contains("capture thread after 3 frames published"),
            "{text}"
        );
    }
}
