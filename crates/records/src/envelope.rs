//! The workspace's one checksummed file format: a header line, then the body.
//!
//! ```text
//! <magic> v<version> [<name>=<value> ...] crc32=<8 hex digits> bytes=<n>
//! <body>
//! ```
//!
//! `crc32` is the CRC-32 (IEEE, as zlib's `crc32`) of the body's bytes and `bytes` its length,
//! both over everything after the first `\n`. Names and values hold no space, `=` or newline.
//! Reading is two steps, so that a format can refuse an older or newer version by its number
//! before it asks for fields that version may lack: [`Header::parse`] reads the header line,
//! and [`Header::verify`] checks the body against it.

use thiserror::Error;

/// What is wrong with a file that should be an envelope.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum EnvelopeError {
    /// The file does not start with the format's name.
    #[error("not a `{magic}` file (it does not start with `{magic} v`)")]
    NotThisFormat {
        /// The format's name.
        magic: String,
    },
    /// The header line is missing or malformed.
    #[error("bad header line: {0}")]
    BadHeader(String),
    /// The body is shorter or longer than the header says.
    #[error("its body has {actual} bytes, the header says {expected} (truncated or edited)")]
    Length {
        /// The header's `bytes`.
        expected: usize,
        /// The body's length.
        actual: usize,
    },
    /// The body's CRC-32 is not the header's.
    #[error("its checksum does not match (corrupted or edited)")]
    Checksum,
}

/// The envelope of `body`: the header line of format `magic`, version `version`, the `fields`
/// in order, the body's CRC-32 and length; then the body.
///
/// # Panics
/// If `magic` or a field's name or value is empty or holds a space, `=` or a newline (the
/// caller's names are constants and its values numbers or checked names).
pub fn seal(magic: &str, version: u32, fields: &[(&str, &str)], body: &[u8]) -> Vec<u8> {
    let plain = |s: &str| !s.is_empty() && !s.contains([' ', '=', '\n', '\r']);
    assert!(plain(magic), "format name {magic:?}");
    let mut header = vec![format!("{magic} v{version}")];
    for (name, value) in fields {
        assert!(plain(name) && plain(value), "header field {name:?} = {value:?}");
        header.push(format!("{name}={value}"));
    }
    header.push(format!("crc32={:08x}", crc32fast::hash(body)));
    header.push(format!("bytes={}\n", body.len()));
    let mut out = header.join(" ").into_bytes();
    out.extend_from_slice(body);
    out
}

/// A parsed header line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header<'a> {
    /// The format version.
    pub version: u32,
    /// Every `name=value` field after the version, in order (`crc32` and `bytes` included).
    pub fields: Vec<(&'a str, &'a str)>,
}

impl<'a> Header<'a> {
    /// The header of `bytes`, a file of format `magic`, and the body after it. Nothing about
    /// the body is checked yet.
    ///
    /// # Errors
    /// [`EnvelopeError::NotThisFormat`] if `bytes` does not start with `magic v`;
    /// [`EnvelopeError::BadHeader`] if the line has no end, is not text, or a field is not
    /// `name=value`.
    pub fn parse(bytes: &'a [u8], magic: &str) -> Result<(Self, &'a [u8]), EnvelopeError> {
        if !bytes.starts_with(format!("{magic} v").as_bytes()) {
            return Err(EnvelopeError::NotThisFormat { magic: magic.to_string() });
        }
        let end = bytes
            .iter()
            .position(|&b| b == b'\n')
            .ok_or_else(|| EnvelopeError::BadHeader("the header line has no end".into()))?;
        let line = std::str::from_utf8(&bytes[..end])
            .map_err(|_| EnvelopeError::BadHeader("the header line is not UTF-8".into()))?;
        let mut words = line[magic.len() + 1..].split(' ');
        let version = words.next().unwrap_or("");
        let version = version[1..]
            .parse()
            .map_err(|_| EnvelopeError::BadHeader(format!("version {version:?} is not `v<number>`")))?;
        let fields = words
            .map(|w| {
                w.split_once('=')
                    .ok_or_else(|| EnvelopeError::BadHeader(format!("field {w:?} is not name=value")))
            })
            .collect::<Result<_, _>>()?;
        Ok((Self { version, fields }, &bytes[end + 1..]))
    }

    /// The value of field `name`, if the header has it.
    pub fn field(&self, name: &str) -> Option<&'a str> {
        self.fields.iter().find(|(n, _)| *n == name).map(|(_, v)| *v)
    }

    /// Checks `body` against the header's `bytes` and `crc32`.
    ///
    /// # Errors
    /// [`EnvelopeError::BadHeader`] if either field is missing or not a number;
    /// [`EnvelopeError::Length`] or [`EnvelopeError::Checksum`] if the body fails it.
    pub fn verify(&self, body: &[u8]) -> Result<(), EnvelopeError> {
        let number = |name: &str, radix| {
            let value =
                self.field(name).ok_or_else(|| EnvelopeError::BadHeader(format!("it lacks `{name}`")))?;
            u64::from_str_radix(value, radix)
                .map_err(|_| EnvelopeError::BadHeader(format!("`{name}` = {value:?} is not a number")))
        };
        let crc = number("crc32", 16)?;
        let expected = number("bytes", 10)? as usize;
        if body.len() != expected {
            return Err(EnvelopeError::Length { expected, actual: body.len() });
        }
        if u64::from(crc32fast::hash(body)) != crc {
            return Err(EnvelopeError::Checksum);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sealed_body_reads_back_and_every_changed_byte_is_caught() {
        let body = br#"{"values":[1.5,-2.25]}"#;
        let good = seal("test-format", 3, &[("unit", "seed0-pg"), ("config", "00ff")], body);
        let (header, read) = Header::parse(&good, "test-format").unwrap();
        assert_eq!((header.version, read), (3, &body[..]));
        assert_eq!(header.field("unit"), Some("seed0-pg"));
        assert_eq!(header.field("config"), Some("00ff"));
        assert_eq!(header.field("crc32"), Some(format!("{:08x}", crc32fast::hash(body)).as_str()));
        header.verify(read).unwrap();
        for i in 0..good.len() {
            let mut bad = good.clone();
            bad[i] = if bad[i] == b'7' { b'8' } else { b'7' };
            let caught = Header::parse(&bad, "test-format").and_then(|(h, b)| {
                h.verify(b)?;
                // A changed field value passes the body's checks; the caller compares it.
                (h.fields == header.fields && h.version == 3).then_some(()).ok_or(EnvelopeError::Checksum)
            });
            assert!(caught.is_err(), "byte {i} changed and accepted");
        }
        // Truncation, and another format.
        let (h, b) = Header::parse(&good[..good.len() - 1], "test-format").unwrap();
        assert_eq!(h.verify(b), Err(EnvelopeError::Length { expected: body.len(), actual: body.len() - 1 }));
        assert!(matches!(Header::parse(&good, "other"), Err(EnvelopeError::NotThisFormat { .. })));
        assert!(matches!(
            Header::parse(b"test-format v3 crc32=0", "test-format"),
            Err(EnvelopeError::BadHeader(_))
        ));
    }
}
