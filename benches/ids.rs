//! Thousands of ids: what one object costs in reconstruction, and a frame of 10,000 ids.
//!
//! The frame is a 1200×800 orthographic render of four bumpy heightfield strips (the
//! passes of `common/scenes.rs`, with reflection), whose id buffer is then cut into a grid
//! of cells, each cell its own id: 125 × 80 cells of 9.6 × 10 pixels = 10,000 ids of 90–100
//! pixels, as a Cryptomatte-era frame of many small objects holds; every pixel embossed.
//! The rows give the whole `reconstruct` (median of the runs) for 1,000 and 10,000 ids, with
//! and without the reflection passes, and the same frame reconstructed as 4 ids (the strips:
//! the same pixels) as the baseline measured in the same run. The fixed cost per object is
//! (time − the 4-id diffuse-only time) / ids. Objects under
//! `ReflectionOptions::min_pixels` (1,024 by default) get no reflection map, so the frame of
//! 960-pixel ids builds none; the 4 strips build one each.
//!
//! Run: `cargo bench --bench ids`. Prints a markdown table for docs/speed.md (and the rows of BENCHMARKS.md).

mod common;
#[path = "common/scenes.rs"]
mod scenes;
#[path = "common/strips.rs"]
mod strips;

use common::{full_run, machine, time_ms};
use shapecomp::core::image::Image;
use shapecomp::core::reconstruct::{reconstruct, IdSelection, ReconstructOptions};
use shapecomp::core::reflection::environment::ReflectionOptions;

const W: usize = 1200;
const H: usize = 800;

/// The id buffer cut into `cols × rows` cells, ids 1.. in row order.
fn cells(cols: usize, rows: usize) -> Image {
    let mut id = Image::filled(W, H, 1, 0.0);
    for y in 0..H {
        for x in 0..W {
            let (cx, cy) = (x * cols / W, y * rows / H);
            id.pixel_mut(x, y)[0] = (1 + cy * cols + cx) as f32;
        }
    }
    id
}

fn main() {
    let mut scene = strips::strip_scene(W, H);
    let modified = scene.embossed(0.7);
    let strips_id = scene.id.clone();
    let runs = if full_run() { 5 } else { 1 };
    // `-- diffuse` or `-- reflection`: that half of the table only.
    let only = |name: &str| std::env::args().skip(1).filter(|a| !a.starts_with('-')).all(|a| a == name);
    println!("Machine: {}; {W}x{H} frame, every pixel edited; median of {runs} runs.\n", machine());
    println!("| ids | pixels per id | reflection passes | reflection maps built | reconstruct (ms) | per id over the 4-id diffuse baseline (µs) |");
    println!("| ---: | ---: | --- | ---: | ---: | ---: |");
    let mut baseline = None;
    for reflection in [false, true] {
        if !only(if reflection { "reflection" } else { "diffuse" }) {
            continue;
        }
        let opts = ReconstructOptions {
            ids: IdSelection::All,
            reflection: reflection.then(ReflectionOptions::default),
            max_objects: 20_000,
            ..Default::default()
        };
        for (cols, rows) in [(0, 0), (40, 25), (125, 80)] {
            scene.id = if cols == 0 { strips_id.clone() } else { cells(cols, rows) };
            let ids = if cols == 0 { 4 } else { cols * rows };
            let frame = scene.frame(true);
            let mut last = None;
            let (median, _) = time_ms(runs, || {
                last = Some(reconstruct(&frame, Some(&modified.view()), &opts, &mut |_, _| {}).unwrap().1);
            });
            let report = last.unwrap();
            assert_eq!(report.objects.len(), ids, "every id reconstructed");
            let maps = report.objects.iter().filter(|o| o.reflection.is_ok()).count();
            if cols == 0 && !reflection {
                baseline = Some(median);
            }
            let per_id = match baseline {
                Some(b) if cols != 0 => format!("{:.0}", (median - b) / ids as f64 * 1e3),
                _ => String::new(),
            };
            println!(
                "| {ids} | {} | {} | {maps} | {median:.0} | {per_id} |",
                W * H / ids,
                if reflection { "yes" } else { "no" },
            );
        }
    }
}
