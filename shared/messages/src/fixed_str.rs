//! A string of fixed capacity that can live in shared memory.

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;
use serde::{de, Deserialize, Deserializer, Serialize, Serializer};

/// UTF-8 text of at most `N` bytes, stored inline and zero-padded.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "iceoryx2", derive(ZeroCopySend))]
#[repr(C)]
pub struct FixedStr<const N: usize> {
    len: u8,
    bytes: [u8; N],
}

/// Service, topic and vehicle names: short identifiers.
pub type Name = FixedStr<24>;

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FixedStrError {
    /// The text does not fit; names are kept short so that messages stay small.
    #[error("`{text}` is {len} bytes long, at most {capacity} fit")]
    TooLong {
        text: String,
        len: usize,
        capacity: usize,
    },
    #[error("`{0}`: use letters, digits, '-' and '_'")]
    NotAnIdentifier(String),
}

impl<const N: usize> FixedStr<N> {
    const CAPACITY_FITS_U8: () = assert!(N <= u8::MAX as usize);

    /// A name that is also safe as a part of a Zenoh key expression or an iceoryx2 service
    /// name (vehicle and service ids): letters, digits, '-' and '_', not empty. Wildcards such
    /// as `*` or a `/` would let one vehicle's topics match another's.
    pub fn identifier(text: &str) -> Result<Self, FixedStrError> {
        let usable = !text.is_empty()
            && text
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if !usable {
            return Err(FixedStrError::NotAnIdentifier(text.to_owned()));
        }
        Self::new(text)
    }

    pub fn new(text: &str) -> Result<Self, FixedStrError> {
        let () = Self::CAPACITY_FITS_U8;
        if text.len() > N {
            return Err(FixedStrError::TooLong {
                text: text.to_owned(),
                len: text.len(),
                capacity: N,
            });
        }
        let mut bytes = [0u8; N];
        bytes[..text.len()].copy_from_slice(text.as_bytes());
        Ok(Self {
            len: text.len() as u8,
            bytes,
        })
    }

    /// Like [`FixedStr::new`], but cuts the text at the last character boundary that fits:
    /// for free-form reasons and details, where a shortened text beats none.
    pub fn truncated(text: &str) -> Self {
        let mut end = text.len().min(N);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        Self::new(&text[..end]).expect("cut to capacity")
    }

    /// The text; bytes that are not valid UTF-8 (a corrupt shared-memory payload) read as "".
    pub fn as_str(&self) -> &str {
        let len = usize::from(self.len).min(N);
        core::str::from_utf8(&self.bytes[..len]).unwrap_or("")
    }
}

impl<const N: usize> Default for FixedStr<N> {
    fn default() -> Self {
        Self {
            len: 0,
            bytes: [0; N],
        }
    }
}

impl<const N: usize> core::fmt::Debug for FixedStr<N> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        core::fmt::Debug::fmt(self.as_str(), f)
    }
}

impl<const N: usize> core::fmt::Display for FixedStr<N> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl<const N: usize> Serialize for FixedStr<N> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.as_str())
    }
}

impl<'de, const N: usize> Deserialize<'de> for FixedStr<N> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let text = <std::borrow::Cow<'de, str>>::deserialize(deserializer)?;
        Self::new(&text).map_err(de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_identifier_is_safe_in_a_key_expression() {
        assert!(Name::identifier("uav-1_b").is_ok());
        for bad in ["", "uav/1", "uav*", "$uav", "a b"] {
            assert_eq!(
                Name::identifier(bad),
                Err(FixedStrError::NotAnIdentifier(bad.to_owned())),
                "{bad}"
            );
        }
        assert!(matches!(
            Name::identifier(&"a".repeat(25)),
            Err(FixedStrError::TooLong { .. })
        ));
    }

    #[test]
    fn text_that_fits_round_trips() {
        assert_eq!(Name::new("gimbal").unwrap().as_str(), "gimbal");
    }

    #[test]
    fn text_that_does_not_fit_is_refused() {
        assert!(matches!(
            FixedStr::<4>::new("fusion"),
            Err(FixedStrError::TooLong { len: 6, .. })
        ));
    }

    #[test]
    fn truncation_keeps_whole_characters() {
        assert_eq!(FixedStr::<4>::truncated("abcé").as_str(), "abc");
    }

    #[test]
    fn corrupt_length_reads_as_at_most_capacity() {
        let mut s = FixedStr::<4>::new("ab").unwrap();
        s.len = 200;
        assert_eq!(s.as_str(), "ab\0\0");
    }
}
