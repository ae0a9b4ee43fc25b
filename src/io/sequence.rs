//! Frame sequences: numbered paths and frame lists.
//!
//! A path pattern holds the frame number as a run of `#` (padded to the run's length:
//! `beauty.####.exr` → `beauty.0007.exr`) or as printf `%d` / `%0Nd`. Every occurrence
//! in the path is replaced. A frame list is comma-separated items `N`, `A-B` or `A-BxS`
//! (every S-th frame from A to B inclusive), e.g. `1-10x2,15`.

use crate::core::error::{Error, Result};

/// Largest number of frames a list may expand to.
pub const MAX_FRAMES: usize = 1_000_000;

/// Whether a path holds a frame-number pattern.
pub fn has_pattern(path: &str) -> bool {
    path.contains('#') || find_printf(path, 0).is_some()
}

/// `(start, end, width)` of the next `%d` / `%0Nd` / `%Nd` at or after `from`.
fn find_printf(s: &str, from: usize) -> Option<(usize, usize, usize)> {
    let b = s.as_bytes();
    let mut i = from;
    while i < b.len() {
        if b[i] == b'%' {
            let mut j = i + 1;
            while j < b.len() && b[j].is_ascii_digit() {
                j += 1;
            }
            // Widths of more than two digits are not frame numbers (and could allocate absurdly).
            if j < b.len() && b[j] == b'd' && j - i <= 3 {
                let width = s[i + 1..j].parse::<usize>().unwrap_or(0);
                return Some((i, j + 1, width));
            }
        }
        i += 1;
    }
    None
}

/// The path of `frame` (≥ 0) in a pattern; an error if the path has no pattern.
pub fn frame_path(pattern: &str, frame: u32) -> Result<String> {
    if !has_pattern(pattern) {
        return Err(Error::invalid_parameter(
            "path",
            format!("'{pattern}' has no frame number pattern (#### or %04d)"),
        ));
    }
    let mut out = String::with_capacity(pattern.len() + 4);
    let mut rest = pattern;
    while !rest.is_empty() {
        let hash = rest.find('#');
        let printf = find_printf(rest, 0);
        match (hash, printf) {
            (Some(h), p) if p.is_none_or(|(s, _, _)| h < s) => {
                let run = rest[h..].bytes().take_while(|c| *c == b'#').count();
                out.push_str(&rest[..h]);
                out.push_str(&format!("{frame:0run$}"));
                rest = &rest[h + run..];
            }
            (_, Some((s, e, width))) => {
                out.push_str(&rest[..s]);
                out.push_str(&format!("{frame:0width$}"));
                rest = &rest[e..];
            }
            _ => {
                out.push_str(rest);
                rest = "";
            }
        }
    }
    Ok(out)
}

/// Parses a frame list (`1-10`, `1-10x2`, `1,3,5`, combinations), in the given order.
pub fn parse_frames(spec: &str) -> Result<Vec<u32>> {
    let bad = |item: &str, why: &str| {
        Error::invalid_parameter("--frames", format!("'{item}' {why} (use N, A-B or A-BxS, comma-separated)"))
    };
    let num = |s: &str, item: &str| s.trim().parse::<u32>().map_err(|_| bad(item, "is not a frame number"));
    let mut frames = Vec::new();
    for item in spec.split(',').map(str::trim) {
        if item.is_empty() {
            return Err(bad(item, "is empty"));
        }
        let (range, step) = match item.split_once(['x', 'X', ':']) {
            Some((r, s)) => (r, num(s, item)?),
            None => (item, 1),
        };
        if step == 0 {
            return Err(bad(item, "has a step of 0"));
        }
        let (a, b) = match range.split_once('-') {
            Some((a, b)) => (num(a, item)?, num(b, item)?),
            None if step == 1 => {
                let a = num(range, item)?;
                (a, a)
            }
            None => return Err(bad(item, "has a step but no range")),
        };
        if b < a {
            return Err(bad(item, "ends before it starts"));
        }
        let n = ((b - a) / step) as usize + 1;
        if frames.len() + n > MAX_FRAMES {
            return Err(bad(item, &format!("makes more than {MAX_FRAMES} frames")));
        }
        frames.extend((a..=b).step_by(step as usize));
    }
    Ok(frames)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expands_hashes_and_printf() {
        assert_eq!(frame_path("a/beauty.####.exr", 7).unwrap(), "a/beauty.0007.exr");
        assert_eq!(frame_path("b.#.exr", 123).unwrap(), "b.123.exr");
        assert_eq!(frame_path("c.%04d.exr", 42).unwrap(), "c.0042.exr");
        assert_eq!(frame_path("d.%d.exr", 42).unwrap(), "d.42.exr");
        assert_eq!(frame_path("e_##_%03d.exr", 5).unwrap(), "e_05_005.exr");
        assert_eq!(frame_path("100%.####.exr", 1).unwrap(), "100%.0001.exr");
        assert!(frame_path("plain.exr", 1).is_err());
        assert!(!has_pattern("plain%s.exr"));
        assert!(!has_pattern("wide%123d.exr"));
    }

    #[test]
    fn parses_frame_lists() {
        assert_eq!(parse_frames("1-3").unwrap(), vec![1, 2, 3]);
        assert_eq!(parse_frames("1-10x4").unwrap(), vec![1, 5, 9]);
        assert_eq!(parse_frames("1,3, 5").unwrap(), vec![1, 3, 5]);
        assert_eq!(parse_frames("7,1-2").unwrap(), vec![7, 1, 2]);
        for bad in ["", "3-1", "1-5x0", "a", "1,,2", "5x2", "-3"] {
            assert!(parse_frames(bad).is_err(), "{bad}");
        }
    }
}
