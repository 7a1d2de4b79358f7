//! Seeds: a candidate's (or a mesh sample's) random numbers depend only on
//! the request seed and its indices, never on the thread that ran it, so
//! results are identical for any pool size.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// splitmix64's increment, 2^64 / phi.
pub const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// One step of splitmix64: the increment, then [`mix64`].
pub fn splitmix64(z: u64) -> u64 {
    mix64(z.wrapping_add(GOLDEN_GAMMA))
}

/// splitmix64's finaliser: a bijective 64-bit mix.
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Hash of a seed and a list of indices, chained through [`splitmix64`].
pub fn derive_seed(seed: u64, parts: &[u64]) -> u64 {
    parts.iter().fold(splitmix64(seed), |acc, &p| splitmix64(acc ^ p))
}

/// Stream tags keep the different uses of one request seed apart.
pub mod stream {
    /// psi_pose_init draws: (point, init).
    pub const POSE_INIT: u64 = 1;
    /// Mesh sample draws: (point, init, sample).
    pub const MESH_SAMPLE: u64 = 2;
    /// Level-5 release noise: (candidate index, noise sample).
    pub const RELEASE_NOISE: u64 = 3;
    /// Level-5 draw of the stone's shape: (candidate index, noise sample).
    pub const RELEASE_SHAPE: u64 = 4;
}

/// A ChaCha8 generator for one stream and index tuple.
pub fn rng_for(seed: u64, stream: u64, parts: &[u64]) -> ChaCha8Rng {
    let mut all = Vec::with_capacity(parts.len() + 1);
    all.push(stream);
    all.extend_from_slice(parts);
    ChaCha8Rng::seed_from_u64(derive_seed(seed, &all))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn seeds_differ_by_every_index_and_are_stable() {
        let mut seen = HashSet::new();
        for p in 0..20u64 {
            for i in 0..3u64 {
                for s in 0..3u64 {
                    assert!(seen.insert(derive_seed(7, &[stream::MESH_SAMPLE, p, i, s])));
                }
            }
        }
        assert_eq!(derive_seed(7, &[1, 2]), derive_seed(7, &[1, 2]));
        assert_ne!(derive_seed(7, &[1, 2]), derive_seed(7, &[2, 1]));
        assert_ne!(derive_seed(7, &[1, 2]), derive_seed(8, &[1, 2]));
    }
}
