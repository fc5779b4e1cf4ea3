//! The exponential of the terrain models: table-driven, vectorisable, platform-independent.
//!
//! The power laws of [`crate::model`] spend much of their time in `exp` (`P^a = exp(a ln P)`,
//! `n m` of them per evaluation of a fit's residuals, `ln P` taken once per fit). Called once
//! per element through the platform's library, `exp` cannot be vectorised and costs a call and
//! an error-handling wrapper each time (13 % of a fit of trf_case0's resistance on glibc,
//! by a profile). This module is an `exp` in plain IEEE arithmetic (no fused
//! multiply–add, which Rust never contracts to), so [`exp_scaled`] runs over a slice without
//! a call per element (about twice as fast as glibc's per element here), and every platform
//! (glibc, musl, macOS, the `libm` crate without `std`) gives the same bits for it. A fit
//! still meets the platform in `ln P` (`sqrt` is correctly rounded everywhere; `ln` is the
//! platform's). No well-kept crate offers such an `exp`:
//! `libm` is a port of FreeBSD's (correct, but slower than glibc's here), and SIMD crates'
//! `exp` (the `wide` crate's) were no faster on baseline x86-64.
//!
//! # Algorithm (Tang, "Table-driven implementation of the exponential function in IEEE
//! floating-point arithmetic", ACM TOMS 15(2), 1989)
//!
//! With `N = 128`, `k = round(x N / ln 2)` and `r = x − k ln 2 / N` (`|r| ≤ ln 2 / 2N ≈ 0.0027`),
//!
//! ```text
//! exp(x) = 2^(k div N) · 2^((k mod N)/N) · e^r
//!        ≈ 2^e · T_j · (1 + τ_j + r + r²/2 + r³/6 + r⁴/24 + r⁵/120)
//! ```
//!
//! with `T_j` the f64 nearest `2^(j/N)` and `τ_j = (2^(j/N) − T_j)/T_j` its relative tail
//! (both correctly rounded, computed by `tools/exp_table.py` in 60-digit decimal arithmetic;
//! a test checks `(T_j (1 + τ_j))^128 = 2^j` in double-double arithmetic). The truncated
//! series errs by `r⁶/720 < 5.5e-19`, far below an ulp. `k` comes from the "shift" trick
//! (`x N/ln 2 + 1.5·2⁵²` rounds to an integer in the low mantissa bits); `ln 2 / N` is split
//! Cody–Waite style into a 36-bit head, whose product with `|k| < 2¹⁷` is exact, and a tail.
//! `2^e` is added to `T_j`'s exponent field. The result is `s + s·q` with `s = 2^e T_j` and
//! `q` the bracket less one (`|q| < 0.0028`): the roundings inside `q` and `s·q` are about
//! 2⁻⁶¹ of `s`, so the error is the final addition's half ulp plus a few hundredths of an ulp
//! (below `x ≈ −702` the product `s·q` is subnormal, which adds up to 2⁻⁷ ulp: 0.513 ulp at
//! `x = −703.58…`, a reviewer's mpmath check). Measured: 10⁷ random arguments in
//! `[−720, 720]` and `[−10, 10]`, every one within 1 ulp of glibc's `exp` and 0.11 % not
//! equal to it; the tests check 3·10⁵ (in those two ranges and in `[−10⁻³, 10⁻³]`).
//!
//! Arguments outside `[−704, 704]` (results below about 1e−306 or above 1e305, subnormals,
//! overflow to ∞), NaN and ±∞ go to the platform's `exp`, where IEEE's special cases live;
//! in that range the result is the platform's.
//!
//! ```
//! use terrastride_core::exp::{exp, exp_scaled};
//! assert_eq!(exp(0.0), 1.0);
//! // Powers P^−1.3 from ln P, for P = 30 mm, 120 mm and 1e238 (the last outside the table:
//! // its result, about 4e−310, is subnormal, and the platform's exp gives it).
//! let ln_p = [30f64.ln(), 120f64.ln(), 1e238f64.ln()];
//! let mut pw = [0.0; 3];
//! exp_scaled(-1.3, &ln_p, &mut pw);
//! for (l, p) in ln_p.iter().zip(&pw) {
//!     assert_eq!(*p, exp(-1.3 * l)); // the slice form gives the scalar form's bits
//!     assert!((p / (-1.3 * l).exp() - 1.0).abs() < 3e-16);
//! }
//! assert!(pw[2] > 0.0 && pw[2] < f64::MIN_POSITIVE);
//! ```

// The platform's `exp` (`std`'s, or `libm`'s without `std`) through num-traits.
use crate::math::Float;

/// `|x|` up to which the table path is used (see the module doc).
pub const TABLE_RANGE: f64 = 704.0;

const N: usize = 128;
/// `N / ln 2`.
const INV_LN2_N: f64 = 184.6649652337873;
/// `1.5 · 2⁵²`: adding it rounds `x N / ln 2` to an integer held in the low mantissa bits.
const SHIFT: f64 = 6755399441055744.0;
/// `ln 2 / N` to 36 significant bits (so that `k · LN2_HI_N` is exact for `|k| < 2¹⁷`).
const LN2_HI_N: f64 = 0.005415212348111709;
/// `ln 2 / N − LN2_HI_N`, rounded.
const LN2_LO_N: f64 = 1.2864023111638346e-14;
const C3: f64 = 1.0 / 6.0;
const C4: f64 = 1.0 / 24.0;
const C5: f64 = 1.0 / 120.0;

/// `(T_j, τ_j)` as bit patterns, printed by `tools/exp_table.py`.
const TABLE_BITS: [(u64, u64); N] = [
    (0x3ff0000000000000, 0x0000000000000000),
    (0x3ff0163da9fb3335, 0x3c9b3b4f1a88bf6e),
    (0x3ff02c9a3e778061, 0xbc7160139cd8dc5d),
    (0x3ff04315e86e7f85, 0xbc905e7a108766d1),
    (0x3ff059b0d3158574, 0x3c8cd2523567f613),
    (0x3ff0706b29ddf6de, 0xbc8bce8023f98efa),
    (0x3ff0874518759bc8, 0x3c60f74e61e6c861),
    (0x3ff09e3ecac6f383, 0x3c90a3e45b33d399),
    (0x3ff0b5586cf9890f, 0x3c979aa65d837b6d),
    (0x3ff0cc922b7247f7, 0x3c8eb51a92fdeffc),
    (0x3ff0e3ec32d3d1a2, 0x3c3ebe3d702f9cd1),
    (0x3ff0fb66affed31b, 0xbc6a033489906e0b),
    (0x3ff11301d0125b51, 0xbc9556522a2fbd0e),
    (0x3ff12abdc06c31cc, 0xbc5080ef8c4eea55),
    (0x3ff1429aaea92de0, 0xbc91c923b9d5f416),
    (0x3ff15a98c8a58e51, 0x3c80d3e3e95c55af),
    (0x3ff172b83c7d517b, 0xbc801b15eaa59348),
    (0x3ff18af9388c8dea, 0xbc8f1ff055de323d),
    (0x3ff1a35beb6fcb75, 0x3c8b898c3f1353bf),
    (0x3ff1bbe084045cd4, 0xbc96d99c7611eb26),
    (0x3ff1d4873168b9aa, 0x3c9aecf73e3a2f60),
    (0x3ff1ed5022fcd91d, 0xbc8fe782cb86389d),
    (0x3ff2063b88628cd6, 0x3c8a6f4144a6c38d),
    (0x3ff21f49917ddc96, 0x3c807a05b0e4047d),
    (0x3ff2387a6e756238, 0x3c968efde3a8a894),
    (0x3ff251ce4fb2a63f, 0x3c875e18f274487d),
    (0x3ff26b4565e27cdd, 0x3c80472b981fe7f2),
    (0x3ff284dfe1f56381, 0xbc96b87b3f71085e),
    (0x3ff29e9df51fdee1, 0x3c82f7e16d09ab31),
    (0x3ff2b87fd0dad990, 0xbc3d219b1a6fbffa),
    (0x3ff2d285a6e4030b, 0x3c8b3782720c0ab4),
    (0x3ff2ecafa93e2f56, 0x3c6e149289cecb8f),
    (0x3ff306fe0a31b715, 0x3c834d754db0abb6),
    (0x3ff32170fc4cd831, 0x3c864201e2ac744c),
    (0x3ff33c08b26416ff, 0x3c8fdd395dd3f84a),
    (0x3ff356c55f929ff1, 0xbc86a3803b8e5b04),
    (0x3ff371a7373aa9cb, 0xbc924aedcc4b5068),
    (0x3ff38cae6d05d866, 0xbc9907f81b512d8e),
    (0x3ff3a7db34e59ff7, 0xbc71d1e83e9436d2),
    (0x3ff3c32dc313a8e5, 0xbc991919b3ce1b15),
    (0x3ff3dea64c123422, 0x3c859f48a72a4c6d),
    (0x3ff3fa4504ac801c, 0xbc9312607a28698a),
    (0x3ff4160a21f72e2a, 0xbc58a78f4817895b),
    (0x3ff431f5d950a897, 0xbc7c2c9b67499a1b),
    (0x3ff44e086061892d, 0x3c4363ed60c2ac11),
    (0x3ff46a41ed1d0057, 0x3c9666093b0664ef),
    (0x3ff486a2b5c13cd0, 0x3c6ecce1daa10379),
    (0x3ff4a32af0d7d3de, 0x3c93ff8e3f0f1230),
    (0x3ff4bfdad5362a27, 0x3c7690cebb7aafb0),
    (0x3ff4dcb299fddd0d, 0x3c931dbdeb54e077),
    (0x3ff4f9b2769d2ca7, 0xbc8f94340071a38e),
    (0x3ff516daa2cf6642, 0xbc87deccdc93a349),
    (0x3ff5342b569d4f82, 0xbc78dec6bd0f385f),
    (0x3ff551a4ca5d920f, 0xbc861246ec7b5cf6),
    (0x3ff56f4736b527da, 0x3c93350518fdd78e),
    (0x3ff58d12d497c7fd, 0x3c7b98b72f8a9b05),
    (0x3ff5ab07dd485429, 0x3c9063e1e21c5409),
    (0x3ff5c9268a5946b7, 0x3c34c7855019c6ea),
    (0x3ff5e76f15ad2148, 0x3c9432e62b64c035),
    (0x3ff605e1b976dc09, 0xbc8ce44a6199769f),
    (0x3ff6247eb03a5585, 0xbc8c33c53bef4da8),
    (0x3ff6434634ccc320, 0xbc845378892be9ae),
    (0x3ff6623882552225, 0xbc93cedd78565858),
    (0x3ff68155d44ca973, 0x3c5710aa807e1964),
    (0x3ff6a09e667f3bcd, 0xbc93b3efbf5e2228),
    (0x3ff6c012750bdabf, 0xbc6a12ad8734b982),
    (0x3ff6dfb23c651a2f, 0xbc6367efb86da9ee),
    (0x3ff6ff7df9519484, 0xbc80dc3d54e08851),
    (0x3ff71f75e8ec5f74, 0xbc781f647e5a3ecf),
    (0x3ff73f9a48a58174, 0xbc86ee4ac08b7db0),
    (0x3ff75feb564267c9, 0xbc8619321e55e68a),
    (0x3ff780694fde5d3f, 0x3c909ccb5e09d4d3),
    (0x3ff7a11473eb0187, 0xbc7b32dcb94da51d),
    (0x3ff7c1ed0130c132, 0x3c94ecfd5467c06b),
    (0x3ff7e2f336cf4e62, 0x3c65ebe1abd66c55),
    (0x3ff80427543e1a12, 0xbc88a1c52fb3cf42),
    (0x3ff82589994cce13, 0xbc9369b6f13b3734),
    (0x3ff8471a4623c7ad, 0xbc805e843a19ff1e),
    (0x3ff868d99b4492ed, 0xbc94d450d872576e),
    (0x3ff88ac7d98a6699, 0x3c90ad675b0e8a00),
    (0x3ff8ace5422aa0db, 0x3c8db72fc1f0eab4),
    (0x3ff8cf3216b5448c, 0xbc65b6609cc5e7ff),
    (0x3ff8f1ae99157736, 0x3c7bf68359f35f44),
    (0x3ff9145b0b91ffc6, 0xbc93091fa71e3d83),
    (0x3ff93737b0cdc5e5, 0xbc5da9b88b6c1e29),
    (0x3ff95a44cbc8520f, 0xbc6c23f97c90b959),
    (0x3ff97d829fde4e50, 0xbc92434322f4f9aa),
    (0x3ff9a0f170ca07ba, 0xbc85ca6cd7668e4b),
    (0x3ff9c49182a3f090, 0x3c71affc2b91ce27),
    (0x3ff9e86319e32323, 0x3c6dd235e10a73bb),
    (0x3ffa0c667b5de565, 0xbc87c50422622263),
    (0x3ffa309bec4a2d33, 0x3c8b1c86e3e231d5),
    (0x3ffa5503b23e255d, 0xbc91bbd1d3bcbb15),
    (0x3ffa799e1330b358, 0x3c90cc319cee31d2),
    (0x3ffa9e6b5579fdbf, 0x3c8469846e735ab3),
    (0x3ffac36bbfd3f37a, 0xbc82dfcd978e9db4),
    (0x3ffae89f995ad3ad, 0x3c8c1a7792cb3387),
    (0x3ffb0e07298db666, 0xbc907b8f4ad1d9fa),
    (0x3ffb33a2b84f15fb, 0xbc55c3d956dcaeba),
    (0x3ffb59728de5593a, 0xbc90a40e3da6f640),
    (0x3ffb7f76f2fb5e47, 0xbc68d6f438ad9334),
    (0x3ffba5b030a1064a, 0xbc91eee26b588a35),
    (0x3ffbcc1e904bc1d2, 0x3c74ffd70a5fddcd),
    (0x3ffbf2c25bd71e09, 0xbc91bdfbfa9298ac),
    (0x3ffc199bdd85529c, 0x3c736eae30af0cb3),
    (0x3ffc40ab5fffd07a, 0x3c8ee3325c9ffd94),
    (0x3ffc67f12e57d14b, 0x3c84e08fd10959ac),
    (0x3ffc8f6d9406e7b5, 0x3c63cdaf384e1a67),
    (0x3ffcb720dcef9069, 0x3c676b2c6c921968),
    (0x3ffcdf0b555dc3fa, 0xbc808a1883ccb5d2),
    (0x3ffd072d4a07897c, 0xbc8fad5d3ffffa6f),
    (0x3ffd2f87080d89f2, 0xbc900dae3875a949),
    (0x3ffd5818dcfba487, 0x3c74a385a63d07a7),
    (0x3ffd80e316c98398, 0xbc82919e2040220f),
    (0x3ffda9e603db3285, 0x3c8e5a50d5c192ac),
    (0x3ffdd321f301b460, 0x3c843a59ac016b4b),
    (0x3ffdfc97337b9b5f, 0xbc82d52107b43e1f),
    (0x3ffe264614f5a129, 0xbc892ab93b470dc9),
    (0x3ffe502ee78b3ff6, 0x3c74b604603a88d3),
    (0x3ffe7a51fbc74c83, 0x3c83c5ec519d7271),
    (0x3ffea4afa2a490da, 0xbc8ff7128fd391f0),
    (0x3ffecf482d8e67f1, 0xbc8dae98e223747d),
    (0x3ffefa1bee615a27, 0x3c8ec3bc41aa2008),
    (0x3fff252b376bba97, 0x3c842b94c3a9eb32),
    (0x3fff50765b6e4540, 0x3c8a64a931d185ee),
    (0x3fff7bfdad9cbe14, 0xbc8e37bae43be3ed),
    (0x3fffa7c1819e90d8, 0x3c77893b4d91cd9d),
    (0x3fffd3c22b8f71f1, 0x3c5305c14160cc89),
];

static SCALE: [f64; N] = column(0);
static TAIL: [f64; N] = column(1);

const fn column(c: usize) -> [f64; N] {
    let mut out = [0.0; N];
    let mut j = 0;
    while j < N {
        out[j] = f64::from_bits(if c == 0 {
            TABLE_BITS[j].0
        } else {
            TABLE_BITS[j].1
        });
        j += 1;
    }
    out
}

/// The table path, valid for `|x| ≤ TABLE_RANGE` (garbage, but no panic, elsewhere).
#[inline(always)]
fn exp_table(x: f64) -> f64 {
    let z = x * INV_LN2_N + SHIFT;
    let ki = z.to_bits();
    let kd = z - SHIFT;
    let r = x - kd * LN2_HI_N - kd * LN2_LO_N;
    let j = (ki % N as u64) as usize;
    // The low bits of `ki` hold k in two's complement (SHIFT's own bits are zero there), so
    // `(ki >> 7) << 52` is `(k div N) << 52` modulo 2⁶⁴: `2^e` added to T_j's exponent.
    let scale = f64::from_bits(SCALE[j].to_bits().wrapping_add((ki >> 7) << 52));
    let r2 = r * r;
    let q = TAIL[j] + r + r2 * (0.5 + r * C3) + r2 * r2 * (C4 + r * C5);
    scale + scale * q
}

/// `eˣ`: the table path for `|x| ≤ 704` (the same bits on every platform, about half an ulp),
/// the platform's `exp` elsewhere (module doc).
#[inline]
pub fn exp(x: f64) -> f64 {
    if x.abs() <= TABLE_RANGE {
        exp_table(x)
    } else {
        Float::exp(x)
    }
}

/// `out_j = e^(a·x_j)` for each `j` (the powers `P^a` from `ln P`), with exactly the bits of
/// `exp(a * x_j)`. The table path runs over the whole slice without a branch, so it
/// vectorises; elements outside its range are redone by the platform's `exp` in a second pass,
/// which runs only if there are any.
///
/// # Panics
/// If `out` and `xs` differ in length (a caller's bug, not data).
pub fn exp_scaled(a: f64, xs: &[f64], out: &mut [f64]) {
    assert_eq!(xs.len(), out.len(), "exp_scaled: one output per argument");
    let mut outside = false;
    for (o, &x) in out.iter_mut().zip(xs) {
        let ax = a * x;
        let inside = ax.abs() <= TABLE_RANGE;
        outside |= !inside;
        // Outside the range the value is replaced below; 0 keeps the table path harmless.
        *o = exp_table(if inside { ax } else { 0.0 });
    }
    if outside {
        for (o, &x) in out.iter_mut().zip(xs) {
            let ax = a * x;
            // NaN fails the range test too, and goes to the platform's exp.
            let inside = ax.abs() <= TABLE_RANGE;
            if !inside {
                *o = Float::exp(ax);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in ulps between two finite doubles of the same sign.
    fn ulps(a: f64, b: f64) -> u64 {
        (a.to_bits() as i64).abs_diff(b.to_bits() as i64)
    }

    /// `a · b` exactly, as `(p, e)` with `p = fl(a b)` (Dekker's product, no FMA needed).
    fn two_prod(a: f64, b: f64) -> (f64, f64) {
        let split = |x: f64| {
            let c = 134217729.0 * x; // 2²⁷ + 1
            let hi = c - (c - x);
            (hi, x - hi)
        };
        let p = a * b;
        let ((ah, al), (bh, bl)) = (split(a), split(b));
        (p, ((ah * bh - p) + ah * bl + al * bh) + al * bl)
    }

    #[test]
    fn table_entries_raised_to_the_128th_power_are_powers_of_two() {
        // (T_j (1 + τ_j))^128 = 2^j, by seven squarings in double-double arithmetic. An error
        // of one ulp in T_j would show as 128 ulps ≈ 3e-14; the check is at 1e-27.
        for j in 0..N {
            let (t, tau) = (SCALE[j], TAIL[j]);
            assert!(
                (1.0..2.0).contains(&t) && tau.abs() < f64::EPSILON,
                "entry {j}"
            );
            let (mut hi, mut lo) = (t, t * tau);
            for _ in 0..7 {
                let (p, e) = two_prod(hi, hi);
                let e = e + 2.0 * hi * lo + lo * lo;
                hi = p + e;
                lo = e - (hi - p);
            }
            let two_j = (j as f64).exp2();
            let rel = ((hi - two_j) + lo) / two_j;
            assert!(rel.abs() < 1e-27, "entry {j}: relative error {rel:e}");
        }
    }

    #[test]
    fn within_one_ulp_of_the_platform_exp_everywhere_in_the_table_range() {
        let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
        let mut uniform = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut differ = 0;
        let total = 3 * 100_000;
        for half_width in [720.0, 10.0, 1e-3] {
            for _ in 0..total / 3 {
                let x = (2.0 * uniform() - 1.0) * half_width;
                let (ours, platform) = (exp(x), Float::exp(x));
                assert!(
                    ulps(ours, platform) <= 1,
                    "exp({x:e}) = {ours:e}, platform {platform:e}"
                );
                differ += usize::from(ours != platform);
            }
        }
        // glibc's exp is itself within about 0.5 ulp: the two agree on nearly every argument
        // (a platform with a less accurate exp could fail this count, not the 1-ulp bound).
        assert!(
            differ * 100 < total,
            "{differ} of {total} differ from the platform's exp"
        );
    }

    #[test]
    fn special_values_and_the_range_edges() {
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-0.0), 1.0);
        assert!(ulps(exp(1.0), core::f64::consts::E) <= 1);
        assert!(exp(f64::NAN).is_nan());
        assert_eq!(exp(f64::INFINITY), f64::INFINITY);
        assert_eq!(exp(f64::NEG_INFINITY), 0.0);
        assert_eq!(exp(710.0), f64::INFINITY);
        for x in [
            TABLE_RANGE,
            -TABLE_RANGE,
            703.999,
            -703.999,
            5e-324,
            -5e-324,
        ] {
            assert!(ulps(exp(x), Float::exp(x)) <= 1, "exp({x:e})");
        }
        // Past the table range the platform's exp decides, subnormal results included.
        for x in [704.5, -704.5, -740.0, -745.1, 709.7] {
            assert_eq!(exp(x).to_bits(), Float::exp(x).to_bits(), "exp({x:e})");
        }
        // Across a table boundary (k = 1, j = 1) the function keeps increasing.
        let x = core::f64::consts::LN_2 / 128.0 * 0.5;
        let (below, above) = (
            f64::from_bits(x.to_bits() - 1),
            f64::from_bits(x.to_bits() + 1),
        );
        assert!(exp(below) <= exp(x) && exp(x) <= exp(above));
    }

    #[test]
    fn exp_scaled_gives_the_scalar_bits_inside_and_outside_the_table_range() {
        let xs = [
            0.0,
            3.4,
            -2.0,
            250.0,
            1e3,
            f64::NAN,
            -800.0,
            f64::INFINITY,
            1e-300,
        ];
        for a in [1.3, -3.0, 0.0, 2.9] {
            let mut out = [0.0; 9];
            exp_scaled(a, &xs, &mut out);
            for (x, o) in xs.iter().zip(&out) {
                let want = exp(a * x);
                // A NaN's sign and payload are unspecified in Rust (constant folding and the
                // hardware may differ), so NaN is compared as NaN, everything else bit for bit.
                let same = if want.is_nan() {
                    o.is_nan()
                } else {
                    o.to_bits() == want.to_bits()
                };
                assert!(same, "a {a}, x {x}: {o:e} against {want:e}");
            }
        }
    }
}
