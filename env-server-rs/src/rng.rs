//! An env's random generator: numpy's default one (PCG64 seeded through a
//! `SeedSequence`), which is what gymnasium's `np_random` is. The same seed
//! then draws the same starts, slips and choices as the Python server's envs,
//! so a client can tell the two servers apart only by speed.
//!
//! Written from numpy's documented algorithms (`numpy.random.SeedSequence`,
//! `numpy.random.PCG64`, `Generator.random`/`uniform`/`integers`) and checked
//! against numpy's own draws (the tests below; `env-server/tests/
//! test_rust_server.py` compares whole episodes with the Python server's).

/// gymnasium's seeding rule on numpy's generator: seeded from the OS until
/// the first seed, reseeded by every reset that carries one.
#[derive(Debug, Clone)]
pub struct EnvRng(Pcg64);

impl EnvRng {
    /// Seeded from the OS, as `np_random(None)` is (128 bits of entropy).
    pub fn new() -> Self {
        let seed = (u128::from(entropy()) << 64) | u128::from(entropy());
        EnvRng(Pcg64::seeded(seed))
    }

    /// `np_random(seed)` when a seed is given; the same stream otherwise.
    pub fn reseed(&mut self, seed: Option<u64>) {
        if let Some(seed) = seed {
            self.0 = Pcg64::seeded(seed.into());
        }
    }

    /// numpy's `uniform(low, high)`: in `[low, high)`.
    pub fn uniform(&mut self, low: f64, high: f64) -> f64 {
        low + (high - low) * self.0.next_f64()
    }

    /// numpy's `integers(n)`: uniform in `[0, n)`, `n` at least 1, drawn as
    /// numpy draws it (Lemire's method on 32-bit halves below 2^32).
    pub fn below(&mut self, n: u64) -> u64 {
        let range = n.saturating_sub(1);
        if range == 0 {
            0 // numpy draws nothing for a single value
        } else if range < u64::from(u32::MAX) {
            let excl = range as u32 + 1;
            let draw = |g: &mut Pcg64| u64::from(g.next_u32()) * u64::from(excl);
            let mut m = draw(&mut self.0);
            let threshold = excl.wrapping_neg() % excl;
            while (m as u32) < threshold {
                m = draw(&mut self.0);
            }
            m >> 32
        } else if range == u64::from(u32::MAX) {
            self.0.next_u32().into()
        } else if range == u64::MAX {
            self.0.next_u64()
        } else {
            let excl = range + 1;
            let draw = |g: &mut Pcg64| u128::from(g.next_u64()) * u128::from(excl);
            let mut m = draw(&mut self.0);
            let threshold = excl.wrapping_neg() % excl;
            while (m as u64) < threshold {
                m = draw(&mut self.0);
            }
            (m >> 64) as u64
        }
    }
}

impl Default for EnvRng {
    fn default() -> Self {
        Self::new()
    }
}

/// 64 bits from the OS (ids, unseeded generators).
pub(crate) fn entropy() -> u64 {
    let mut bytes = [0u8; 8];
    getrandom::fill(&mut bytes).expect("the OS has a random source");
    u64::from_le_bytes(bytes)
}

/// numpy's PCG64: a 128-bit LCG with the XSL-RR output, and the spare upper
/// half of a 64-bit draw kept for the next 32-bit one.
#[derive(Debug, Clone)]
struct Pcg64 {
    state: u128,
    increment: u128,
    spare_half: Option<u32>,
}

const PCG_MULTIPLIER: u128 = 0x2360_ed05_1fc6_5da4_4385_df64_9fcc_f645;

impl Pcg64 {
    /// `PCG64(SeedSequence(seed))`.
    fn seeded(seed: u128) -> Self {
        let [s0, s1, i0, i1] = seed_sequence_state(seed);
        let start = (u128::from(s0) << 64) | u128::from(s1);
        let stream = (u128::from(i0) << 64) | u128::from(i1);
        let mut g = Pcg64 {
            state: 0,
            increment: (stream << 1) | 1,
            spare_half: None,
        };
        g.advance();
        g.state = g.state.wrapping_add(start);
        g.advance();
        g
    }

    fn advance(&mut self) {
        self.state = self
            .state
            .wrapping_mul(PCG_MULTIPLIER)
            .wrapping_add(self.increment);
    }

    fn next_u64(&mut self) -> u64 {
        self.advance();
        let s = self.state;
        (((s >> 64) as u64) ^ (s as u64)).rotate_right((s >> 122) as u32)
    }

    fn next_u32(&mut self) -> u32 {
        if let Some(half) = self.spare_half.take() {
            return half;
        }
        let next = self.next_u64();
        self.spare_half = Some((next >> 32) as u32);
        next as u32
    }

    /// In `[0, 1)` with 53 random bits.
    fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// `SeedSequence(seed).generate_state(4, uint64)`: the seed's 32-bit words
/// hashed into a pool of four, then drawn out as eight words.
fn seed_sequence_state(seed: u128) -> [u64; 4] {
    const INIT_A: u32 = 0x43b0_d7e5;
    const MULT_A: u32 = 0x931e_8875;
    const INIT_B: u32 = 0x8b51_f9dd;
    const MULT_B: u32 = 0x58f3_8ded;
    const MIX_MULT_L: u32 = 0xca01_f9dd;
    const MIX_MULT_R: u32 = 0x4973_f715;
    let xorshift = |v: u32| v ^ (v >> 16);
    let mut hash_const = INIT_A;
    let mut hashmix = |v: u32| {
        let v = v ^ hash_const;
        hash_const = hash_const.wrapping_mul(MULT_A);
        xorshift(v.wrapping_mul(hash_const))
    };
    let mix = |x: u32, y: u32| {
        xorshift(
            MIX_MULT_L
                .wrapping_mul(x)
                .wrapping_sub(MIX_MULT_R.wrapping_mul(y)),
        )
    };
    // The seed's little-endian 32-bit words, one per slot of the pool (a
    // missing word hashes like a zero one; a u128 has no more than four).
    let mut pool = [0u32; 4];
    for (i, p) in pool.iter_mut().enumerate() {
        *p = hashmix((seed >> (32 * i)) as u32);
    }
    for src in 0..4 {
        for dst in 0..4 {
            if src != dst {
                let hashed = hashmix(pool[src]);
                pool[dst] = mix(pool[dst], hashed);
            }
        }
    }
    let mut hash_const = INIT_B;
    let out: Vec<u32> = (0..8)
        .map(|i| {
            let v = pool[i % 4] ^ hash_const;
            hash_const = hash_const.wrapping_mul(MULT_B);
            xorshift(v.wrapping_mul(hash_const))
        })
        .collect();
    [0, 1, 2, 3].map(|i| u64::from(out[2 * i]) | (u64::from(out[2 * i + 1]) << 32))
}

#[cfg(test)]
mod tests {
    use super::*;

    // Reference values printed by numpy 2.4 (env-server/requirements.lock),
    // with the numpy calls each test names.

    #[test]
    fn seed_sequence_is_numpys() {
        // np.random.SeedSequence(s).generate_state(4, np.uint64)
        assert_eq!(seed_sequence_state(0), SEED_0_STATE);
        assert_eq!(seed_sequence_state(SEED_BIG.into()), SEED_BIG_STATE);
    }

    #[test]
    fn draws_are_numpys() {
        // g = np.random.Generator(np.random.PCG64(42));
        // [g.random(), g.integers(3), g.uniform(-0.05, 0.05), g.integers(2**40), g.integers(99)] x 2
        let mut rng = EnvRng(Pcg64::seeded(42));
        let mut got = Vec::new();
        for _ in 0..2 {
            got.push(rng.0.next_f64().to_bits());
            got.push(rng.below(3));
            got.push(rng.uniform(-0.05, 0.05).to_bits());
            got.push(rng.below(1 << 40));
            got.push(rng.below(99));
        }
        assert_eq!(got, DRAWS_42);
    }

    const SEED_0_STATE: [u64; 4] = [
        0xdb2c_d7e7_b0f4_78be,
        0xabf4_641a_2c71_ba49,
        0x20c6_ed6d_9d7b_8d41,
        0x2c40_99de_223c_39d4,
    ];
    const SEED_BIG: u64 = u64::MAX - 12_344;
    const SEED_BIG_STATE: [u64; 4] = [
        0x1374_d37c_7052_43b8,
        0x32a9_9545_1414_d343,
        0x338e_4336_a1d7_184d,
        0xecaa_2b76_be91_fd66,
    ];
    // f64s as their bits.
    const DRAWS_42: [u64; 10] = [
        0x3fe8_c43f_79a2_db24,
        1,
        0x3fa2_5c36_f3af_c536,
        766_764_256_790,
        43,
        0x3fb8_1c01_b533_9380,
        1,
        0x3f9a_bd9e_dfe4_f0e8,
        864_286_843_831,
        96,
    ];

    #[test]
    fn a_single_value_draws_nothing() {
        let (mut a, mut b) = (EnvRng(Pcg64::seeded(7)), EnvRng(Pcg64::seeded(7)));
        assert_eq!(a.below(1), 0);
        assert_eq!(a.0.next_u64(), b.0.next_u64());
    }
}
