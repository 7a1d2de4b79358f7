//! A byte mutator for the property tests that fuzz what users send (mesh
//! files here, request encodings in the server): replace, insert or
//! delete bytes of a valid input, as a mutation fuzzer does.

/// `seed` with each edit `(position, byte, kind)` applied in turn: kind 0
/// replaces the byte at `position` (modulo the length), 1 inserts one, 2
/// deletes one (kinds taken modulo 3; on an empty input, bytes are
/// appended).
pub fn mutate(seed: &[u8], edits: &[(usize, u8, u8)]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for &(at, byte, kind) in edits {
        let i = at % (b.len() + 1);
        match kind % 3 {
            0 if i < b.len() => b[i] = byte,
            1 => b.insert(i, byte),
            _ if i < b.len() => {
                b.remove(i);
            }
            _ => b.push(byte),
        }
    }
    b
}

#[cfg(test)]
mod tests {
    use super::mutate;

    #[test]
    fn edits_replace_insert_and_delete() {
        assert_eq!(mutate(b"abc", &[(1, b'x', 0)]), b"axc");
        assert_eq!(mutate(b"abc", &[(1, b'x', 1)]), b"axbc");
        assert_eq!(mutate(b"abc", &[(1, b'x', 2)]), b"ac");
        assert_eq!(mutate(b"abc", &[(3, b'x', 0)]), b"abcx");
        assert_eq!(mutate(b"", &[(7, b'x', 2)]), b"x");
    }
}
