//! The scan's arithmetic: the products of a block (`LANES` items, dimension-major) with a
//! group of queries. [`Avx2`] writes it in AVX2 with FMA (the compiler keeps generic sums in
//! memory), for CPUs found at run time to have both; [`Portable`] in plain code elsewhere.
//! Both sum each product with the same fused multiply-adds in the same order, so their
//! answers are equal bit for bit (tested), and a binary built for any x86-64 picks the fast
//! one where it can.

use super::LANES;

/// One instruction set's version of the scan's arithmetic. The methods take the kernel by
/// value: an [`Avx2`] exists only where the CPU has the instructions, which makes calling
/// them sound.
pub(super) trait Kernel: Copy {
    /// Each query's `LANES` sums.
    type Sums<const Q: usize>: Copy;

    fn zero<const Q: usize>(self) -> Self::Sums<Q>;

    /// Adds row `j` of `block` times each query's value `j` to its sums.
    ///
    /// # Safety
    /// `block` holds at least `j + 1` rows of `LANES` values and every query `j + 1` values
    /// (unchecked in [`Avx2`]: a single query's row is two multiply-adds, which checks would
    /// double).
    unsafe fn add_row<const Q: usize>(
        self,
        sums: &mut Self::Sums<Q>,
        block: &[f32],
        queries: &[&[f32]; Q],
        j: usize,
    );

    fn add_into<const Q: usize>(self, sums: &mut Self::Sums<Q>, other: &Self::Sums<Q>);

    /// Whether a sum of query `q` is at most `bound`.
    fn any_within<const Q: usize>(self, sums: &Self::Sums<Q>, q: usize, bound: f32) -> bool;

    fn lanes<const Q: usize>(self, sums: &Self::Sums<Q>, q: usize) -> [f32; LANES];
}

/// The products of `block` with `Q` queries: one multiply-add per dimension, query and lane.
/// Groups of 4 or more sum the dimensions in order; up to 3 queries hold too few sums to hide
/// the multiply-add's latency, so their even and odd dimensions are summed apart and added at
/// the end. A query's sums therefore round differently in small and large groups, which the
/// candidates' margin covers.
#[inline(always)]
pub(super) fn block_sums<K: Kernel, const Q: usize>(
    kernel: K,
    block: &[f32],
    queries: [&[f32]; Q],
) -> K::Sums<Q> {
    let rows = block.len() / LANES;
    assert!(block.len() == rows * LANES && queries.iter().all(|q| q.len() >= rows));
    let mut even = kernel.zero::<Q>();
    // SAFETY (every `add_row`): j < rows, and the block and the queries hold `rows` rows
    // (asserted).
    if Q > 3 {
        for j in 0..rows {
            unsafe { kernel.add_row(&mut even, block, &queries, j) };
        }
        return even;
    }
    let mut odd = even;
    for j in (0..rows).step_by(2) {
        unsafe { kernel.add_row(&mut even, block, &queries, j) };
        if j + 1 < rows {
            unsafe { kernel.add_row(&mut odd, block, &queries, j + 1) };
        }
    }
    kernel.add_into(&mut even, &odd);
    even
}

/// Asks for `block` in cache, a line (16 values) at a time, and its last value's line.
#[inline(always)]
pub(super) fn prefetch(block: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    for value in block.chunks(16).map(|line| &line[0]).chain(block.last()) {
        // SAFETY: SSE is part of every x86-64; a prefetch only hints, and the address is a
        // value of `block`.
        unsafe {
            std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(
                std::ptr::from_ref(value).cast(),
            )
        };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = block;
}

/// Plain code, for every CPU.
#[derive(Clone, Copy)]
pub(super) struct Portable;

impl Kernel for Portable {
    type Sums<const Q: usize> = [[f32; LANES]; Q];

    fn zero<const Q: usize>(self) -> Self::Sums<Q> {
        [[0.0; LANES]; Q]
    }

    /// This one checks its indices.
    unsafe fn add_row<const Q: usize>(
        self,
        sums: &mut Self::Sums<Q>,
        block: &[f32],
        queries: &[&[f32]; Q],
        j: usize,
    ) {
        let row = &block[j * LANES..][..LANES];
        for (sum, q) in sums.iter_mut().zip(queries) {
            for (s, x) in sum.iter_mut().zip(row) {
                *s = q[j].mul_add(*x, *s);
            }
        }
    }

    fn add_into<const Q: usize>(self, sums: &mut Self::Sums<Q>, other: &Self::Sums<Q>) {
        for (s, o) in sums.iter_mut().flatten().zip(other.iter().flatten()) {
            *s += *o;
        }
    }

    fn any_within<const Q: usize>(self, sums: &Self::Sums<Q>, q: usize, bound: f32) -> bool {
        sums[q].iter().fold(false, |hit, v| hit | (*v <= bound))
    }

    fn lanes<const Q: usize>(self, sums: &Self::Sums<Q>, q: usize) -> [f32; LANES] {
        sums[q]
    }
}

#[cfg(target_arch = "x86_64")]
pub(super) use avx2::Avx2;

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{Kernel, LANES};
    use std::arch::x86_64::*;

    /// AVX2 and FMA, which this CPU has: made only by [`Avx2::detect`].
    #[derive(Clone, Copy)]
    pub struct Avx2(());

    impl Avx2 {
        pub fn detect() -> Option<Self> {
            (is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"))
                .then_some(Self(()))
        }
    }

    // SAFETY (every intrinsic below): an `Avx2` exists only where the CPU has AVX2 and FMA
    // (`detect`); the loads and stores are bounded as each comment says.
    impl Kernel for Avx2 {
        /// Each query's 16 sums, as two 8-lane vectors held in registers.
        type Sums<const Q: usize> = [[__m256; 2]; Q];

        #[inline(always)]
        fn zero<const Q: usize>(self) -> Self::Sums<Q> {
            [[unsafe { _mm256_setzero_ps() }; 2]; Q]
        }

        #[inline(always)]
        unsafe fn add_row<const Q: usize>(
            self,
            sums: &mut Self::Sums<Q>,
            block: &[f32],
            queries: &[&[f32]; Q],
            j: usize,
        ) {
            // The loads read the 16 values of row j and one value of each query, there by
            // the caller's contract.
            unsafe {
                let row = block.as_ptr().add(j * LANES);
                let (lo, hi) = (_mm256_loadu_ps(row), _mm256_loadu_ps(row.add(8)));
                for (sum, query) in sums.iter_mut().zip(queries) {
                    let x = _mm256_broadcast_ss(query.get_unchecked(j));
                    sum[0] = _mm256_fmadd_ps(x, lo, sum[0]);
                    sum[1] = _mm256_fmadd_ps(x, hi, sum[1]);
                }
            }
        }

        #[inline(always)]
        fn add_into<const Q: usize>(self, sums: &mut Self::Sums<Q>, other: &Self::Sums<Q>) {
            for (s, o) in sums.iter_mut().zip(other) {
                unsafe {
                    s[0] = _mm256_add_ps(s[0], o[0]);
                    s[1] = _mm256_add_ps(s[1], o[1]);
                }
            }
        }

        #[inline(always)]
        fn any_within<const Q: usize>(self, sums: &Self::Sums<Q>, q: usize, bound: f32) -> bool {
            unsafe {
                let b = _mm256_set1_ps(bound);
                let lo = _mm256_cmp_ps::<_CMP_LE_OQ>(sums[q][0], b);
                let hi = _mm256_cmp_ps::<_CMP_LE_OQ>(sums[q][1], b);
                _mm256_movemask_ps(_mm256_or_ps(lo, hi)) != 0
            }
        }

        #[inline(always)]
        fn lanes<const Q: usize>(self, sums: &Self::Sums<Q>, q: usize) -> [f32; LANES] {
            let mut out = [0.0f32; LANES];
            // Each store writes 8 of `out`'s 16 values.
            unsafe {
                _mm256_storeu_ps(out.as_mut_ptr(), sums[q][0]);
                _mm256_storeu_ps(out.as_mut_ptr().add(8), sums[q][1]);
            }
            out
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Every lane of `Q` queries' sums over a block of `rows` dimensions.
    fn sums<K: Kernel, const Q: usize>(kernel: K, block: &[f32], queries: &[Vec<f32>]) -> Vec<u32> {
        let group: [&[f32]; Q] = std::array::from_fn(|i| queries[i].as_slice());
        let sums = block_sums(kernel, block, group);
        (0..Q)
            .flat_map(|q| kernel.lanes(&sums, q))
            .map(f32::to_bits)
            .collect()
    }

    fn compare<const Q: usize>(rng: &mut rand_chacha::ChaCha8Rng) -> usize {
        let mut compared = 0;
        for rows in [1, 2, 7, 46] {
            let block: Vec<f32> = (0..rows * LANES)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let queries: Vec<Vec<f32>> = (0..Q)
                .map(|_| (0..rows).map(|_| rng.random_range(-1.0..1.0)).collect())
                .collect();
            let portable = sums::<_, Q>(Portable, &block, &queries);
            #[cfg(target_arch = "x86_64")]
            if let Some(avx2) = Avx2::detect() {
                assert_eq!(
                    sums::<_, Q>(avx2, &block, &queries),
                    portable,
                    "Q {Q}, {rows} rows"
                );
                compared += 1;
            }
            // Within a bound exactly at a lane's sum, and not below every lane.
            let first = f32::from_bits(portable[0]);
            let all = block_sums(
                Portable,
                &block,
                std::array::from_fn::<_, Q, _>(|i| queries[i].as_slice()),
            );
            assert!(Portable.any_within(&all, 0, first));
            let least = portable[..LANES]
                .iter()
                .map(|b| f32::from_bits(*b))
                .fold(f32::INFINITY, f32::min);
            assert!(!Portable.any_within(&all, 0, least - 1.0));
        }
        compared
    }

    #[test]
    fn the_avx2_and_portable_kernels_agree_bit_for_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let compared = compare::<1>(&mut rng)
            + compare::<2>(&mut rng)
            + compare::<3>(&mut rng)
            + compare::<4>(&mut rng)
            + compare::<5>(&mut rng)
            + compare::<6>(&mut rng);
        // This machine has AVX2 (CI's too): the comparison ran, it was not skipped.
        #[cfg(target_arch = "x86_64")]
        assert_eq!(compared, if Avx2::detect().is_some() { 24 } else { 0 });
        #[cfg(not(target_arch = "x86_64"))]
        assert_eq!(compared, 0);
    }
}
