//! Splitting a set across independent runs (`run_bev --shard K/N`, docs/scale_out.md).
//!
//! A frame belongs to shard `fnv1a64(stem) % N`: a fixed hash of the frame's name (its file
//! stem, UTF-8 bytes), so the assignment of a frame never depends on the other frames of the
//! set (adding or removing frames moves none) nor on the process (never Rust's randomized
//! `DefaultHasher`).

use crate::{Error, Result};

/// FNV-1a 64-bit offset basis.
pub const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
/// FNV-1a 64-bit prime.
pub const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// FNV-1a, 64 bits, of `bytes`.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h = FNV_OFFSET;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(FNV_PRIME);
    }
    h
}

/// Shard `index` of `count` (0 <= index < count).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: u64,
    pub count: u64,
}

impl Shard {
    /// `K/N` with 0 <= K < N.
    pub fn parse(text: &str) -> Result<Shard> {
        let bad = |why: &str| {
            Error::invalid(
                "--shard",
                format!("`{text}`: {why}; expected K/N with N >= 1 and K from 0 to N-1, e.g. 0/4"),
            )
        };
        let (k, n) = text.split_once('/').ok_or_else(|| bad("no `/`"))?;
        let index: u64 = k
            .trim()
            .parse()
            .map_err(|_| bad("K is not a whole number"))?;
        let count: u64 = n
            .trim()
            .parse()
            .map_err(|_| bad("N is not a whole number"))?;
        if count == 0 {
            return Err(bad("N is 0"));
        }
        if index >= count {
            return Err(bad("K is not below N"));
        }
        Ok(Shard { index, count })
    }

    /// The shard of a frame name among `count`.
    pub fn of(stem: &str, count: u64) -> u64 {
        fnv1a64(stem.as_bytes()) % count
    }

    /// Whether frame `stem` belongs to this shard.
    pub fn contains(&self, stem: &str) -> bool {
        Shard::of(stem, self.count) == self.index
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a64_reference_values() {
        // The published FNV-1a 64 test vectors.
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn shard_parse_and_errors() {
        assert_eq!(Shard::parse("2/3").unwrap(), Shard { index: 2, count: 3 });
        assert_eq!(Shard::parse("0/1").unwrap().to_string(), "0/1");
        for bad in ["3/3", "1/0", "x/2", "1", "-1/2", "1/2/3"] {
            let e = Shard::parse(bad).unwrap_err().to_string();
            assert!(e.contains("--shard") && e.contains(bad), "{e}");
        }
        // Every frame in exactly one shard.
        for stem in ["000000", "000001", "a", "frame_17"] {
            let n = (0..5)
                .filter(|&k| Shard { index: k, count: 5 }.contains(stem))
                .count();
            assert_eq!(n, 1);
        }
    }
}
