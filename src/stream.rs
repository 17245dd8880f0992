//! Reading whole records from byte streams that may end anywhere (a pipe, a log cut by power
//! loss): the pipe protocol and the log reader share this.

use std::io::{self, Read};

/// Fill `buf` from `input`; returns how many bytes were read, fewer than `buf.len()` only at the
/// end of the stream. Interrupted reads are retried.
pub fn read_full(input: &mut impl Read, buf: &mut [u8]) -> io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match input.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hands out at most 3 bytes per read, with an interruption first.
    struct Trickle<'a>(&'a [u8], bool);

    impl Read for Trickle<'_> {
        fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
            if !self.1 {
                self.1 = true;
                return Err(io::ErrorKind::Interrupted.into());
            }
            let n = buf.len().min(3).min(self.0.len());
            buf[..n].copy_from_slice(&self.0[..n]);
            self.0 = &self.0[n..];
            Ok(n)
        }
    }

    #[test]
    fn fills_across_short_and_interrupted_reads_and_reports_a_short_end() {
        let mut buf = [0u8; 8];
        assert_eq!(
            read_full(&mut Trickle(b"0123456789", false), &mut buf).unwrap(),
            8
        );
        assert_eq!(&buf, b"01234567");
        let mut buf = [0u8; 8];
        assert_eq!(read_full(&mut Trickle(b"012", false), &mut buf).unwrap(), 3);
    }
}
