//! A list of fixed capacity that can live in shared memory.

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::ZeroCopySend;
use serde::{de, ser::SerializeSeq, Deserialize, Deserializer, Serialize, Serializer};

/// Up to `N` items stored inline; only the first `len` are meaningful.
#[derive(Clone, Copy, PartialEq)]
#[repr(C)]
pub struct BoundedVec<T, const N: usize> {
    len: u32,
    items: [T; N],
}

// SAFETY: `#[repr(C)]`, no pointers, and every field is `ZeroCopySend` when `T` is.
#[cfg(feature = "iceoryx2")]
unsafe impl<T: ZeroCopySend, const N: usize> ZeroCopySend for BoundedVec<T, N> {}

/// The list is full: the item was not added.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("list is full ({capacity} items)")]
pub struct CapacityExceeded {
    pub capacity: usize,
}

impl<T: Copy + Default, const N: usize> BoundedVec<T, N> {
    pub const CAPACITY: usize = N;

    pub fn new() -> Self {
        Self {
            len: 0,
            items: [T::default(); N],
        }
    }

    pub fn push(&mut self, item: T) -> Result<(), CapacityExceeded> {
        let len = self.len();
        if len == N {
            return Err(CapacityExceeded { capacity: N });
        }
        self.items[len] = item;
        self.len += 1;
        Ok(())
    }

    /// Builds a list from the first `N` items; returns how many did not fit.
    pub fn from_iter_truncating(items: impl IntoIterator<Item = T>) -> (Self, usize) {
        let mut list = Self::new();
        let mut dropped = 0;
        for item in items {
            if list.push(item).is_err() {
                dropped += 1;
            }
        }
        (list, dropped)
    }

    /// Number of items; a corrupt length from shared memory reads as at most `N`.
    pub fn len(&self) -> usize {
        (self.len as usize).min(N)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn as_slice(&self) -> &[T] {
        &self.items[..self.len()]
    }

    pub fn iter(&self) -> core::slice::Iter<'_, T> {
        self.as_slice().iter()
    }
}

impl<T: Copy + Default, const N: usize> Default for BoundedVec<T, N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Copy + Default + core::fmt::Debug, const N: usize> core::fmt::Debug for BoundedVec<T, N> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_list().entries(self.as_slice()).finish()
    }
}

impl<T: Copy + Default + Serialize, const N: usize> Serialize for BoundedVec<T, N> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut seq = serializer.serialize_seq(Some(self.len()))?;
        for item in self.as_slice() {
            seq.serialize_element(item)?;
        }
        seq.end()
    }
}

impl<'de, T: Copy + Default + Deserialize<'de>, const N: usize> Deserialize<'de>
    for BoundedVec<T, N>
{
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Visitor<T, const N: usize>(core::marker::PhantomData<T>);

        impl<'de, T: Copy + Default + Deserialize<'de>, const N: usize> de::Visitor<'de> for Visitor<T, N> {
            type Value = BoundedVec<T, N>;

            fn expecting(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                write!(f, "a list of at most {N} items")
            }

            fn visit_seq<A: de::SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut list = BoundedVec::new();
                while let Some(item) = seq.next_element()? {
                    list.push(item).map_err(de::Error::custom)?;
                }
                Ok(list)
            }
        }

        deserializer.deserialize_seq(Visitor::<T, N>(core::marker::PhantomData))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn push_beyond_capacity_is_refused_and_keeps_the_list() {
        let mut list = BoundedVec::<u8, 2>::new();
        list.push(1).unwrap();
        list.push(2).unwrap();
        assert_eq!(list.push(3), Err(CapacityExceeded { capacity: 2 }));
        assert_eq!(list.as_slice(), &[1, 2]);
    }

    #[test]
    fn truncating_constructor_counts_what_it_dropped() {
        let (list, dropped) = BoundedVec::<u8, 3>::from_iter_truncating(0..5);
        assert_eq!((list.as_slice(), dropped), (&[0, 1, 2][..], 2));
    }

    #[test]
    fn corrupt_length_reads_as_capacity() {
        let mut list = BoundedVec::<u8, 2>::new();
        list.len = 1000;
        assert_eq!(list.len(), 2);
    }
}
