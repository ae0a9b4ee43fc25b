//! Cache-line requests ahead of the texel and stream reads of recompositing.

use super::*;

/// Cache-line requests ahead of texel reads, where the CPU has them (every x86-64 CPU).
#[derive(Clone, Copy)]
pub(super) struct Prefetch {
    #[cfg(target_arch = "x86_64")]
    pub(super) sse: Option<pulp::core_arch::x86::Sse>,
}

impl Prefetch {
    pub(super) fn new() -> Self {
        Prefetch {
            #[cfg(target_arch = "x86_64")]
            sse: pulp::core_arch::x86::Sse::try_new(),
        }
    }

    /// Requests the lines of the bilinear footprint whose top-left texel is `base` in `map`
    /// (a hint only: never a fault, whatever the index).
    #[inline(always)]
    pub(super) fn footprint<T: Texel>(&self, map: &SphereMap<T>, base: i32) {
        let t = map.texels().as_ptr();
        let base = base as usize;
        let below = base + map.size();
        for i in [base, base + 1, below, below + 1] {
            self.line(t.wrapping_add(i));
        }
    }

    /// Requests the cache line holding `p` (a hint only: never a fault, whatever the address).
    #[inline(always)]
    pub(super) fn line<T>(&self, p: *const T) {
        #[cfg(target_arch = "x86_64")]
        if let Some(sse) = self.sse {
            sse._mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(p.cast());
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = p;
    }
}

/// The cache lines of the input streams' and the output's pixels of a chunk ahead,
/// requested a quarter at a time between the passes over the current chunk.
///
/// The passes over a chunk run mostly on data already in cache, and the CPU's own stream
/// prefetchers follow demand reads: left alone, the memory would idle during the passes and
/// the next chunk's reads would wait for it. Requested all at once, the lines stall the
/// passes instead (that measured no faster); a quarter between each pass measured ~6 %
/// faster for both terms, and the output's lines ~4 % more. With the diffuse term alone the
/// same requests measured ~5 % slower on one machine (AVX2) and 18–27 % faster on another
/// (AVX-512, slower memory for its speed), so they are always made; the reflection passes'
/// lines only where the pixels' reflection is read (docs/speed.md).
pub(super) struct StreamPrefetch {
    /// (start, floats) of each stream's pixels: at most one per input buffer, and the output.
    pub(super) spans: [(*const f32, usize); 12],
    pub(super) count: usize,
    /// The next line: its span and its offset there, in floats.
    pub(super) span: usize,
    pub(super) offset: usize,
    /// Lines per quarter.
    pub(super) quarter: usize,
}

impl StreamPrefetch {
    /// Nothing to request.
    pub(super) fn none() -> Self {
        StreamPrefetch { spans: [(std::ptr::null(), 0); 12], count: 0, span: 0, offset: 0, quarter: 0 }
    }

    /// The lines of pixels `x..x + n` of every stream of `row` (the reflection passes only
    /// if `reflection_read`, the coverage only if `alpha_apart`) and of the output row (`out_row`, `oc` channels a pixel), which
    /// the beauty copy writes first; past the row's end, the next row's, where rows are
    /// stored one after another.
    #[inline(always)]
    pub(super) fn of(
        row: &RowInputs,
        (reflection_read, alpha_apart): (bool, bool),
        (out_row, oc): (&[f32], usize),
        x: usize,
        n: usize,
    ) -> Self {
        let [diffuse, diffuse_color] = row.diffuse.buffers();
        let reflection = row.reflection.filter(|_| reflection_read);
        let [reflection, reflection_color] = reflection.map_or([None, None], |r| r.buffers());
        let refl_occ = row.refl_occ.buffer().filter(|_| reflection_read);
        // A coverage read in place from the beauty's alpha has its lines requested with it.
        let alpha = row.alpha.buffer().filter(|_| alpha_apart);
        let streams = [
            Some(row.beauty),
            Some(row.normal),
            Some(row.modified),
            row.ids.buffer(),
            diffuse,
            diffuse_color,
            reflection,
            reflection_color,
            row.ao.buffer(),
            refl_occ,
            alpha,
        ];
        let output = (out_row.as_ptr().wrapping_add(x * oc), n * oc);
        let mut p = Self::none();
        let mut lines = 0;
        let spans = streams.iter().flatten().map(|c| c.span_hint(x, n)).chain([output]);
        for span in spans.filter(|&(_, floats)| worth_requesting(floats, n)) {
            lines += span.1.div_ceil(FLOATS_PER_LINE);
            p.spans[p.count] = span;
            p.count += 1;
        }
        p.quarter = lines.div_ceil(4);
        p
    }

    /// Requests the next quarter of the lines.
    #[inline(always)]
    pub(super) fn issue_quarter(&mut self, prefetch: &Prefetch) {
        for _ in 0..self.quarter {
            let Some(&(start, len)) = self.spans[..self.count].get(self.span) else { return };
            prefetch.line(start.wrapping_add(self.offset));
            self.offset += FLOATS_PER_LINE;
            if self.offset >= len {
                (self.span, self.offset) = (self.span + 1, 0);
            }
        }
    }
}

/// f32 values per 64-byte cache line.
pub(super) const FLOATS_PER_LINE: usize = 16;

/// Streams with more channels a pixel than this are left to the demand reads: the kernel
/// reads a few of a pixel's channels, and requesting every line of the pixels would cost in
/// proportion to the channels a buffer claims, not to the work (an id buffer of 2^30
/// channels on a 4×1 frame took 20 s to recomposite).
pub(super) const PREFETCH_MAX_CHANNELS: usize = 8;

/// Whether a stream span of `floats` over `n` pixels is requested ahead.
#[inline(always)]
pub(super) fn worth_requesting(floats: usize, n: usize) -> bool {
    floats <= n.saturating_mul(PREFETCH_MAX_CHANNELS)
}

/// How far ahead of the chunk being shaded the input streams are requested, in pixels.
pub(super) const STREAM_AHEAD: usize = 2 * CHUNK;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn many_channel_streams_are_not_requested_ahead() {
        assert!(worth_requesting(64 * 4, 64));
        assert!(worth_requesting(64 * PREFETCH_MAX_CHANNELS, 64));
        assert!(!worth_requesting(64 * (PREFETCH_MAX_CHANNELS + 1), 64));
        assert!(!worth_requesting(4 << 30, 4));
        assert!(worth_requesting(0, 0));
    }
}
