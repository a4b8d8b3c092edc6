//! A text input's lines as a serial terminal captures them: ended by LF, CRLF or CR (a CRLF
//! split across two reads is one end), a UTF-8 byte-order mark on the first, `#` comments,
//! lines longer than [`MAX_LINE`] cut there (memory stays bounded on input that never ends a
//! line), and a live input's pause handed on rather than waited through.

use std::io::BufRead;

use super::TextError;
use crate::io::source::Input;

/// The longest line read, bytes (a serial log's lines are under 100).
pub const MAX_LINE: usize = 1 << 20;

/// How far a read of a line got.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Part {
    /// To its end, consumed.
    End,
    /// Not to its end yet.
    More,
    /// To the input's end; `any`: with bytes of a last line.
    Eof { any: bool },
    /// Nothing more for now, at a line's start: a live input ([`crate::capture`]) has handed
    /// out all it holds, and the chunk so far is to go out.
    Stall,
}

/// Reads an input line by line.
pub(super) struct Lines {
    input: Input,
    /// The current line's bytes, without its end (its first [`MAX_LINE`] when overlong).
    pub(super) buf: Vec<u8>,
    /// The current line's 1-based number, counting every line (0 before the first).
    pub(super) line: u64,
    /// The line in `buf` was longer than [`MAX_LINE`]; `buf` holds its start.
    pub(super) overlong: bool,
    /// The rest of an overlong line is still to be read past.
    rest: bool,
    /// A CR ended the last line; an LF right after it ends nothing more.
    after_cr: bool,
    /// A live input's "nothing more for now" ends the read ([`Lines::next`] is false, and
    /// the next call reads on); otherwise the read waits on. Set where a chunk holds samples
    /// that are to go out.
    pub(super) may_stall: bool,
}

impl Lines {
    pub(super) fn new(input: Input) -> Lines {
        Lines {
            input,
            buf: Vec::new(),
            line: 0,
            overlong: false,
            rest: false,
            after_cr: false,
            may_stall: false,
        }
    }

    /// The bytes read from the input so far.
    pub(super) fn bytes_read(&self) -> u64 {
        self.input.get_ref().count
    }

    /// Reads the next line into `buf` (`overlong` set if it had more than [`MAX_LINE`]
    /// bytes); false at the end of the input, or at a live input's pause where `may_stall`.
    /// An overlong line is given as soon as it is known to be one, its rest read past at the
    /// next call: a line that never ends (`/dev/zero` read as text) is given at once, not
    /// read without end.
    pub(super) fn next(&mut self) -> std::io::Result<bool> {
        self.buf.clear();
        self.overlong = false;
        if std::mem::take(&mut self.rest) {
            while self.read_part(false)? == Part::More {}
        }
        match self.read_part(true)? {
            Part::End => {
                self.line += 1;
                Ok(true)
            }
            Part::More => {
                // Overlong: the rest of it at the next call.
                self.line += 1;
                self.rest = true;
                Ok(true)
            }
            Part::Eof { any } => {
                // A last line with no line end.
                if any {
                    self.line += 1;
                }
                Ok(any)
            }
            // No line, for now: the chunk goes out as it is, and the next one reads on.
            Part::Stall => Ok(false),
        }
    }

    /// Reads up to a line end (consumed), into `buf` where `keep`, else past it. Stops early,
    /// `More`, once the line is known to be longer than [`MAX_LINE`] (a part read past:
    /// after one buffer).
    fn read_part(&mut self, keep: bool) -> std::io::Result<Part> {
        let mut any = false;
        loop {
            let available = match self.input.fill_buf() {
                Ok(b) => b,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                // A live input's pause. Only at a line's start (a live input hands out whole
                // lines), and only where a chunk waits to go out: else read on, which waits.
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    if self.may_stall && keep && !any && self.buf.is_empty() {
                        return Ok(Part::Stall);
                    }
                    continue;
                }
                Err(e) => return Err(e),
            };
            if available.is_empty() {
                return Ok(Part::Eof { any });
            }
            let mut start = 0;
            if std::mem::take(&mut self.after_cr) && available[0] == b'\n' {
                start = 1; // the LF of a CRLF split across two reads
            }
            let take = |buf: &mut Vec<u8>, overlong: &mut bool, bytes: &[u8]| {
                if !keep {
                    return;
                }
                let room = MAX_LINE.saturating_sub(buf.len());
                if bytes.len() > room {
                    *overlong = true;
                }
                buf.extend_from_slice(&bytes[..bytes.len().min(room)]);
            };
            match available[start..]
                .iter()
                .position(|&b| b == b'\n' || b == b'\r')
            {
                Some(at) => {
                    let end = start + at;
                    take(&mut self.buf, &mut self.overlong, &available[start..end]);
                    let cr = available[end] == b'\r';
                    let consumed = if cr && available.get(end + 1) == Some(&b'\n') {
                        end + 2
                    } else {
                        self.after_cr = cr && end + 1 == available.len();
                        end + 1
                    };
                    self.input.consume(consumed);
                    return Ok(Part::End);
                }
                None => {
                    take(&mut self.buf, &mut self.overlong, &available[start..]);
                    let n = available.len();
                    self.input.consume(n);
                    any = true;
                    if self.overlong || !keep {
                        return Ok(Part::More);
                    }
                }
            }
        }
    }
}

/// Line `line`'s text without its comment and surrounding blanks (and, on the first line, a
/// byte-order mark); `None` when nothing is left.
pub(super) fn content(buf: &[u8], line: u64) -> Result<Option<&str>, TextError> {
    let text = std::str::from_utf8(buf).map_err(|e| {
        let at = e.valid_up_to();
        TextError::NotText {
            byte: buf[at],
            column: at + 1,
        }
    })?;
    let text = if line == 1 {
        text.trim_start_matches('\u{feff}')
    } else {
        text
    };
    let content = text.split('#').next().unwrap_or("").trim();
    Ok((!content.is_empty()).then_some(content))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read;

    /// Hands out its bytes in reads of the given sizes (the last one repeated), and at each
    /// `None` a "nothing more for now" (`WouldBlock`), as a live port does.
    struct Reads {
        bytes: Vec<u8>,
        at: usize,
        sizes: Vec<Option<usize>>,
        turn: usize,
    }

    impl Read for Reads {
        fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
            let size = self.sizes[self.turn.min(self.sizes.len() - 1)];
            self.turn += 1;
            let Some(size) = size else {
                return Err(std::io::ErrorKind::WouldBlock.into());
            };
            let n = size.min(out.len()).min(self.bytes.len() - self.at);
            out[..n].copy_from_slice(&self.bytes[self.at..self.at + n]);
            self.at += n;
            Ok(n)
        }
    }

    fn lines_of(bytes: &[u8], sizes: &[Option<usize>]) -> Lines {
        Lines::new(crate::io::source::input(Box::new(Reads {
            bytes: bytes.to_vec(),
            at: 0,
            sizes: sizes.to_vec(),
            turn: 0,
        })))
    }

    /// Every line left, with its number.
    fn all(lines: &mut Lines) -> Vec<(u64, String)> {
        let mut out = Vec::new();
        while lines.next().unwrap() {
            out.push((lines.line, String::from_utf8(lines.buf.clone()).unwrap()));
        }
        out
    }

    fn numbered(texts: &[&str]) -> Vec<(u64, String)> {
        (1..).zip(texts.iter().map(|t| t.to_string())).collect()
    }

    #[test]
    fn lf_crlf_and_cr_each_end_a_line_and_blank_lines_count() {
        let text = b"a\nb\r\nc\rd\r\n\ne";
        let want = numbered(&["a", "b", "c", "d", "", "e"]);
        assert_eq!(all(&mut lines_of(text, &[Some(1 << 20)])), want);
        // Read a byte at a time, a CRLF comes in two reads and is still one line end.
        assert_eq!(all(&mut lines_of(text, &[Some(1)])), want);
        // A CR at the very end ends the last line; nothing more follows it.
        assert_eq!(all(&mut lines_of(b"x\r", &[Some(1)])), numbered(&["x"]));
    }

    #[test]
    fn an_overlong_line_is_given_at_once_cut_and_its_rest_skipped() {
        let mut text = vec![b'7'; MAX_LINE + 10];
        text.extend_from_slice(b"\nnext\n");
        let mut lines = lines_of(&text, &[Some(4096)]);
        assert!(lines.next().unwrap());
        assert!(lines.overlong && lines.buf.len() == MAX_LINE && lines.line == 1);
        assert!(lines.next().unwrap());
        assert_eq!(
            (lines.line, lines.buf.as_slice(), lines.overlong),
            (2, &b"next"[..], false)
        );
        assert!(!lines.next().unwrap());
        // A line exactly MAX_LINE long is whole.
        let mut exact = vec![b'1'; MAX_LINE];
        exact.push(b'\n');
        let mut lines = lines_of(&exact, &[Some(1 << 16)]);
        assert!(lines.next().unwrap() && !lines.overlong && lines.buf.len() == MAX_LINE);
    }

    #[test]
    fn a_live_pause_ends_the_read_only_where_asked_and_loses_nothing() {
        let text = b"1,2,3\n4,5,6\n";
        // A pause after the first line: with may_stall the read stops there ...
        let mut lines = lines_of(text, &[Some(6), None, Some(6)]);
        lines.may_stall = true;
        assert!(lines.next().unwrap());
        assert!(!lines.next().unwrap(), "the pause ends the read");
        assert!(lines.next().unwrap(), "and the next read goes on");
        assert_eq!((lines.line, lines.buf.as_slice()), (2, &b"4,5,6"[..]));
        // ... and without it the read waits through the pause.
        let mut lines = lines_of(text, &[Some(6), None, Some(6)]);
        assert_eq!(all(&mut lines), numbered(&["1,2,3", "4,5,6"]));
    }

    #[test]
    fn content_drops_the_mark_comments_and_blanks_and_names_a_byte_that_is_not_text() {
        assert_eq!(
            content("\u{feff}pan,tilt".as_bytes(), 1),
            Ok(Some("pan,tilt"))
        );
        // A mark anywhere but the file's start is not one.
        assert_eq!(content("\u{feff}x".as_bytes(), 2), Ok(Some("\u{feff}x")));
        assert_eq!(content(b"  1,2,3  # servo at rest", 3), Ok(Some("1,2,3")));
        assert_eq!(content(b"# only a comment", 3), Ok(None));
        assert_eq!(content(b" \t ", 3), Ok(None));
        assert_eq!(
            content(b"12,\xff3", 3),
            Err(TextError::NotText {
                byte: 0xff,
                column: 4
            })
        );
    }
}
