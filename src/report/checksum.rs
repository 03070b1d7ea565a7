//! A stable content checksum, 64-bit FNV-1a, for the files a shard writes: `accumulators.json`
//! records the checksums of `trajectories.csv` (per kept realization) and `figures.json`, and
//! `dsmpc merge` recomputes them. std's `DefaultHasher` is not used because its output may
//! change between Rust releases, and a shard written by one build must verify in another.

use std::io::Write;

/// FNV-1a's 64-bit offset basis.
const OFFSET_BASIS: u64 = 0xcbf2_9ce4_8422_2325;
/// FNV-1a's 64-bit prime.
const PRIME: u64 = 0x0000_0100_0000_01b3;

/// A running 64-bit FNV-1a hash of the bytes given to [`Fnv1a::update`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fnv1a(u64);

impl Default for Fnv1a {
    fn default() -> Self {
        Self(OFFSET_BASIS)
    }
}

impl Fnv1a {
    /// A hash of no bytes yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds `bytes` to the hash.
    pub fn update(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(PRIME);
        }
    }

    /// The hash of the bytes so far as 16 hex digits, the form the files record (a JSON number
    /// would lose digits in readers that parse numbers as doubles).
    pub fn hex(&self) -> String {
        format!("{:016x}", self.0)
    }
}

/// The checksum of `bytes` as 16 hex digits ([`Fnv1a::hex`]).
pub fn checksum_hex(bytes: &[u8]) -> String {
    let mut h = Fnv1a::new();
    h.update(bytes);
    h.hex()
}

/// A writer that hashes exactly the bytes its inner writer accepted, so that a checksum is of
/// the bytes in the file, not of a second rendering of the same values.
#[derive(Debug)]
pub struct HashingWriter<W> {
    inner: W,
    hash: Fnv1a,
}

impl<W: Write> HashingWriter<W> {
    /// Wraps `inner`, with an empty hash.
    pub fn new(inner: W) -> Self {
        Self {
            inner,
            hash: Fnv1a::new(),
        }
    }

    /// The hash of the bytes written since the last call (or since [`HashingWriter::new`]), as
    /// 16 hex digits; the hash starts again empty.
    pub fn take_hex(&mut self) -> String {
        std::mem::take(&mut self.hash).hex()
    }
}

impl<W: Write> Write for HashingWriter<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hash.update(&buf[..n]);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The published FNV-1a 64 test vectors: the checksums in files of earlier builds stay
    /// valid only while these hold.
    #[test]
    fn fnv1a_matches_the_reference_vectors() {
        assert_eq!(checksum_hex(b""), "cbf29ce484222325");
        assert_eq!(checksum_hex(b"a"), "af63dc4c8601ec8c");
        assert_eq!(checksum_hex(b"foobar"), "85944171f73967e8");
    }

    #[test]
    fn the_hashing_writer_hashes_what_it_wrote_and_restarts() {
        let mut w = HashingWriter::new(Vec::new());
        // Formatted output arrives in pieces; the hash is of them all.
        let tail = "bar";
        write!(w, "foo{tail}").unwrap();
        assert_eq!(w.take_hex(), "85944171f73967e8");
        w.write_all(b"a").unwrap();
        assert_eq!(w.take_hex(), "af63dc4c8601ec8c");
        assert_eq!(w.inner, b"foobara");
    }
}
