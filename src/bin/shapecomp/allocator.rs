//! How the process hands freed memory back to the system.
//!
//! glibc's `malloc` serves a block above its mmap threshold (128 KiB to start) from a fresh
//! mapping, returned to the system on `free`. By default the threshold then rises to the
//! size of every such block freed, up to 32 MiB, so that a program that allocates and frees
//! blocks of one size does not map and unmap them over and over. A frame's work is exactly
//! that pattern at a larger scale: decoding frees each file plane after converting it,
//! building the images frees each plane after interleaving it, every object's reconstruction
//! frees its buffers. Once the threshold has risen, those megabytes come from the heap
//! instead, and a freed block inside the heap stays resident until whatever lies above it is
//! freed too. On the 1080p ten-object frame of `tools/peak_memory.sh` that kept 73 MB more
//! resident at the peak than the program ever held at once (docs/speed.md, "Memory").
//!
//! [`return_freed_blocks`] fixes the threshold, which also stops it rising: every block from
//! 1 MiB up is mapped on its own and unmapped when freed. The cost is the page faults of
//! mapping those blocks afresh (docs/speed.md measures both). Other C libraries, and other
//! systems, are left as they are.

/// Blocks from this size up get a mapping of their own (see the module documentation).
pub const MMAP_THRESHOLD: usize = 1 << 20;

/// Fixes glibc's mmap threshold at [`MMAP_THRESHOLD`]; call before any thread starts.
/// Elsewhere, does nothing. Returns whether the setting was made.
pub fn return_freed_blocks() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        let threshold = libc::c_int::try_from(MMAP_THRESHOLD).unwrap_or(libc::c_int::MAX);
        // SAFETY: mallopt changes a parameter of glibc's allocator and reads no memory of
        // ours; glibc documents M_MMAP_THRESHOLD and accepts any value up to
        // HEAP_MAX_SIZE / 2 (32 MiB on 64-bit systems), returning 0 for one it refuses.
        #[allow(unsafe_code)]
        let done = unsafe { libc::mallopt(libc::M_MMAP_THRESHOLD, threshold) };
        done == 1
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn glibc_accepts_the_threshold() {
        let done = return_freed_blocks();
        assert_eq!(done, cfg!(all(target_os = "linux", target_env = "gnu")));
    }
}
