//! Message index by CAN ID without hashing: a direct table for the 2 048
//! standard (11-bit) IDs and a sorted list, binary-searched, for the
//! extended (29-bit) ones. The receive path looks up every frame's ID;
//! a table read costs a few nanoseconds where a SipHash lookup cost tens.

/// No message has this ID (a slot of the standard table).
const NONE: u16 = u16::MAX;

/// Standard IDs are 11 bits.
const STANDARD_IDS: usize = 1 << 11;

/// Message indices by `(id, extended)`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct IdIndex {
    /// Message index of each standard ID ([`NONE`]: unknown). Empty until
    /// the first standard ID is inserted.
    standard: Vec<u16>,
    /// `(id, message index)` of the extended IDs, sorted by ID.
    extended: Vec<(u32, usize)>,
}

impl IdIndex {
    /// An empty index.
    pub(crate) fn new() -> Self {
        Self {
            standard: Vec::new(),
            extended: Vec::new(),
        }
    }

    /// Adds message `index` under `(id, extended)`; `false` (and nothing
    /// changed) if the ID is taken. A standard ID beyond 11 bits, or an
    /// index beyond the table's range, goes to the searched list.
    pub(crate) fn insert(&mut self, id: u32, extended: bool, index: usize) -> bool {
        if self.get(id, extended).is_some() {
            return false;
        }
        let slot = id as usize;
        if !extended
            && slot < STANDARD_IDS
            && let Ok(i) = u16::try_from(index)
            && i != NONE
        {
            if self.standard.is_empty() {
                self.standard = vec![NONE; STANDARD_IDS];
            }
            self.standard[slot] = i;
            return true;
        }
        let key = Self::key(id, extended);
        let at = self.extended.partition_point(|&(k, _)| k < key);
        self.extended.insert(at, (key, index));
        true
    }

    /// The message index of `(id, extended)`.
    #[inline]
    pub(crate) fn get(&self, id: u32, extended: bool) -> Option<usize> {
        if !extended
            && let Some(&i) = self.standard.get(id as usize)
            && i != NONE
        {
            return Some(usize::from(i));
        }
        let key = Self::key(id, extended);
        self.extended
            .binary_search_by_key(&key, |&(k, _)| k)
            .ok()
            .map(|at| self.extended[at].1)
    }

    /// The searched list's key: extended IDs are 29 bits, so bit 31 tells
    /// a (malformed, over-long) standard ID from an extended one.
    fn key(id: u32, extended: bool) -> u32 {
        if extended { id } else { id | 1 << 31 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standard_and_extended_ids_are_apart() {
        let mut x = IdIndex::new();
        assert_eq!(x.get(0x100, false), None);
        assert!(x.insert(0x100, false, 0));
        assert!(x.insert(0x100, true, 1));
        assert!(x.insert(0x1FFF_FFFF, true, 2));
        assert!(x.insert(0x7FF, false, 3));
        assert!(!x.insert(0x100, false, 4), "taken");
        assert!(!x.insert(0x100, true, 4), "taken");
        assert_eq!(x.get(0x100, false), Some(0));
        assert_eq!(x.get(0x100, true), Some(1));
        assert_eq!(x.get(0x1FFF_FFFF, true), Some(2));
        assert_eq!(x.get(0x7FF, false), Some(3));
        assert_eq!(x.get(0x101, false), None);
        assert_eq!(x.get(0x101, true), None);
        assert_eq!(x.get(0x800, false), None, "beyond 11 bits");
        assert_eq!(x.get(u32::MAX, true), None);
    }

    #[test]
    fn an_over_long_standard_id_is_searched() {
        let mut x = IdIndex::new();
        assert!(x.insert(0x800, false, 5));
        assert!(x.insert(0x800, true, 6));
        assert!(x.insert(0x10, false, 70_000), "an index beyond u16");
        assert_eq!(x.get(0x10, false), Some(70_000));
        assert_eq!(x.get(0x800, false), Some(5));
        assert_eq!(x.get(0x800, true), Some(6));
    }
}
