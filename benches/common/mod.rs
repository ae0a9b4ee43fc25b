//! Shared helpers of the bench binaries: a median timer, a small deterministic RNG, the machine.
#![allow(dead_code)]

use std::time::Instant;

/// Whether the binary runs under `cargo bench` (which passes `--bench`); under `cargo test`
/// the benches only check, with one run each, that they work.
pub fn full_run() -> bool {
    std::env::args().any(|a| a == "--bench")
}

/// Median and minimum wall time of `runs` calls of `f` (after one warm-up call), in ms;
/// a single call when not under `cargo bench`.
pub fn time_ms<F: FnMut()>(runs: usize, mut f: F) -> (f64, f64) {
    let runs = if full_run() { runs } else { 1 };
    f();
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    (t[t.len() / 2], t[0])
}

/// The time of one call of `f`, in ms.
pub fn time_once<F: FnMut()>(f: &mut F) -> f64 {
    let s = Instant::now();
    f();
    s.elapsed().as_secs_f64() * 1e3
}

/// Median and quartiles of a sample.
pub struct Quartiles {
    pub lower: f64,
    pub median: f64,
    pub upper: f64,
}

impl Quartiles {
    pub fn of(mut v: Vec<f64>) -> Quartiles {
        v.sort_by(f64::total_cmp);
        let at = |q: usize| v[(v.len() - 1) * q / 4];
        Quartiles { lower: at(1), median: at(2), upper: at(3) }
    }
}

/// A small deterministic generator (xorshift64*), so benches need no extra crate.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_f32(&mut self) -> f32 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 40) as f32) / (1u64 << 24) as f32
    }
}

/// The machine, for the tables.
pub fn machine() -> String {
    let threads = rayon::current_num_threads();
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    format!("{cpu}, {threads} threads")
}
