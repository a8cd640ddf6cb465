//! How one run seed becomes many independent streams, and how a name becomes a seed.

/// SplitMix64's finalizer, a bijective mix of 64 bits (Steele, Lea and Flood 2014).
pub fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seed derived from `seed` for the purpose `domain` and item `index` (SplitMix64 chained):
/// how every crate of this workspace splits one run seed into independent streams.
pub fn derive_seed(seed: u64, domain: u64, index: u64) -> u64 {
    splitmix(splitmix(splitmix(seed) ^ domain) ^ index)
}

/// 64-bit FNV-1a of `bytes`: the workspace's one copy. It keys each task's random streams by
/// its name, fingerprints a reproduction's configuration, and was the checksum of version 1
/// checkpoint files. Not a cryptographic hash.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

#[cfg(test)]
mod tests {
    #[test]
    fn fnv1a_matches_the_published_test_vectors() {
        // Fowler–Noll–Vo reference values for FNV-1a, 64 bits.
        assert_eq!(super::fnv1a(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(super::fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(super::fnv1a(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn splitmix_matches_the_reference_generator() {
        // The first outputs of the reference SplitMix64 generator seeded with 0 (Vigna's
        // splitmix64.c): state += golden gamma, then the finalizer, which is `splitmix` of the
        // previous state.
        let mut state = 0u64;
        let mut next = || {
            let out = super::splitmix(state);
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            out
        };
        assert_eq!(next(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(next(), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(next(), 0x06C4_5D18_8009_454F);
    }
}
