//! The per-instance cache of reconstructions: keys of the pass pixels (a parallel hash) and
//! of the host's labels of the pass images, and the reconstruction of the ids with progress
//! and abort.

use super::*;
use crate::core::environments::Environments;
use crate::core::frame::FrameInputs;
use crate::core::reconstruct::{reconstruct_until, IdSelection};
use crate::ofx::suites::{Effect, OfxResult, Progress};
use std::sync::{Arc, Mutex};

/// Environments kept per instance (frames × render scales).
const CACHE_ENTRIES: usize = 4;

/// One cached reconstruction: the key of its passes' pixels, the key of the host's labels of
/// its pass images (when the host labels them), and the environments.
struct CacheEntry {
    pixels: u64,
    labels: Option<u64>,
    envs: Arc<Environments>,
}

/// A per-instance cache of reconstructed environments.
#[derive(Default)]
pub struct Cache {
    entries: Mutex<Vec<CacheEntry>>,
}

impl Cache {
    /// The environments of the frame `key` describes, made by `make` on a miss (`Ok(None)`:
    /// the render was aborted, nothing is cached). An entry is found by the host's labels of
    /// the pass images when they are the ones it was last found by, else by the hash of the
    /// pixels, computed only then (see [`ReconstructionKey`]). The lock is held while
    /// reconstructing, so concurrent renders of one frame reconstruct it once.
    pub fn get_or_make(
        &self,
        key: &ReconstructionKey,
        make: impl FnOnce() -> OfxResult<Option<Environments>>,
    ) -> OfxResult<Option<Arc<Environments>>> {
        let mut cache = self.entries.lock().unwrap_or_else(|e| e.into_inner());
        // Moves entry `i` to the back (the most recently used) and gives its environments.
        let take = |cache: &mut Vec<CacheEntry>, i: usize, relabel: bool| {
            let mut hit = cache.remove(i);
            if relabel {
                // The same pixels under new labels: found by these from now on.
                hit.labels = unclaimed(cache, key.labels);
            }
            let envs = hit.envs.clone();
            cache.push(hit);
            envs
        };
        if let Some(i) = key.labels.and_then(|l| cache.iter().position(|e| e.labels == Some(l))) {
            return Ok(Some(take(&mut cache, i, false)));
        }
        let pixels = key.pixels()?;
        if let Some(i) = cache.iter().position(|e| e.pixels == pixels) {
            return Ok(Some(take(&mut cache, i, true)));
        }
        let Some(envs) = make()? else { return Ok(None) };
        let envs = Arc::new(envs);
        if cache.len() >= CACHE_ENTRIES {
            cache.remove(0);
        }
        let labels = unclaimed(&mut cache, key.labels);
        cache.push(CacheEntry { pixels, labels, envs: envs.clone() });
        Ok(Some(envs))
    }

    pub fn clear(&self) {
        self.entries.lock().unwrap_or_else(|e| e.into_inner()).clear();
    }
}

/// `labels`, taken from any other entry that holds them (one entry per set of labels), for
/// the entry about to receive them.
fn unclaimed(cache: &mut [CacheEntry], labels: Option<u64>) -> Option<u64> {
    if labels.is_some() {
        cache.iter_mut().filter(|e| e.labels == labels).for_each(|e| e.labels = None);
    }
    labels
}

// ---- cache key -------------------------------------------------------------------------

pub use crate::core::image::hash_view;

/// A cache key under construction.
pub struct Key(pub u64);

impl Key {
    pub fn new() -> Key {
        Key(0xCBF2_9CE4_8422_2325)
    }
    pub fn add(&mut self, x: u64) {
        self.0 = (self.0 ^ x).wrapping_mul(0x1000_0000_01B3).rotate_left(27);
    }
    pub fn add_str(&mut self, s: &str) {
        self.add(s.len() as u64);
        s.bytes().for_each(|b| self.add(u64::from(b)));
    }
}

impl Default for Key {
    fn default() -> Self {
        Key::new()
    }
}

/// What a frame's reconstruction is cached under: everything reconstruction reads (the
/// passes except the beauty's colour, the coverage, the render scale, the reconstruction
/// parameters and, for the edited ids, which ids were edited, not ñ itself, so that moving an
/// edit that keeps the same ids only recomposites).
///
/// The passes enter in one of two ways. Where the host labels every fetched pass image
/// (`kOfxImagePropUniqueIdentifier`, which the OpenFX specification defines for this: a
/// plug-in that caches what it analysed of an image detects a changed image by a changed
/// label), the labels give a key of their own, compared first. Otherwise, and whenever the
/// labels are new, the pixels are hashed ([`hash_view`]): a host that labels each fetch
/// afresh costs the hash, as one without labels does, and a label change over the same
/// pixels finds the same environments. A host that kept a label over changed pixels would
/// keep its environments: the specification rules that out.
pub struct ReconstructionKey<'a> {
    /// The parameters, render scale and edited ids.
    common: u64,
    labels: Option<u64>,
    fetched: &'a Fetched,
}

impl<'a> ReconstructionKey<'a> {
    pub fn new(
        fetched: &'a Fetched,
        params: &ReconstructParams,
        edited: Option<&[f32]>,
        scale: [f64; 2],
    ) -> ReconstructionKey<'a> {
        let mut key = Key::new();
        key.add(scale[0].to_bits());
        key.add(scale[1].to_bits());
        key.add_str(&format!(
            "{:?}|{:?}|{}|{:?}",
            params.ids, params.normal_space, params.camera_file, params.map_size
        ));
        key.add_str(params.camera_json.as_deref().unwrap_or(""));
        // Debug prints every f64 so that it reads back the same: equal strings, equal cameras.
        key.add_str(&format!("{:?}", params.camera_params));
        if let Some(ids) = edited {
            key.add(ids.len() as u64);
            ids.iter().for_each(|id| key.add(u64::from(id.to_bits())));
        }
        let common = key.0;
        // Every pass clip by name, with its image's label or as absent; Source's label
        // covers the coverage, which comes from it.
        let mut labels = Key(common);
        let labelled = PASS_CLIPS.iter().all(|&(name, _, _)| {
            labels.add_str(name);
            match fetched.get(name) {
                None => {
                    labels.add(0);
                    true
                }
                Some((img, _)) => match img.props.get_string(kOfxImagePropUniqueIdentifier, 0) {
                    Ok(label) if !label.is_empty() => {
                        labels.add(1);
                        labels.add_str(&label);
                        true
                    }
                    _ => false,
                },
            }
        });
        ReconstructionKey { common, labels: labelled.then_some(labels.0), fetched }
    }

    /// The key of the pixels: every pass but Source hashed, and the coverage.
    pub fn pixels(&self) -> OfxResult<u64> {
        let mut key = Key(self.common);
        for (name, _, _) in PASS_CLIPS {
            if name == SOURCE {
                continue;
            }
            key.add_str(name);
            if let Some(v) = self.fetched.view(name)? {
                key.add(hash_view(&v));
            }
        }
        if let Some(a) = source_alpha(&self.fetched.required(SOURCE)?) {
            key.add(hash_view(&a.view()));
        }
        Ok(key.0)
    }
}

/// Reconstructs `ids` with a progress bar that advances once per id; `Ok(None)` when the
/// host asked to stop (checked after each batch of objects the library reconstructs side by
/// side). One call of the library for all of them, so that each object's map can borrow
/// from the others' (`reflection::shared`) exactly as the library and the CLI do.
pub fn reconstruct_ids(
    effect: Effect,
    frame: &FrameInputs,
    ids: &[f32],
    params: &ReconstructParams,
) -> OfxResult<Option<Environments>> {
    let progress = Progress::start(effect, "Shapecomp: reconstructing lighting");
    if !progress.update(0.0) || effect.aborted() {
        return Ok(None);
    }
    let opts = params.options(IdSelection::List(ids.to_vec()));
    let mut updated = false;
    let done = reconstruct_until(frame, None, &opts, &mut |done, total| {
        updated = true;
        progress.update(done as f64 / total.max(1) as f64) && !effect.aborted()
    })?;
    let Some((envs, _report)) = done else { return Ok(None) };
    if !updated && !progress.update(1.0) {
        return Ok(None);
    }
    // In the order of `ids`.
    let objects =
        ids.iter().filter_map(|id| envs.objects().iter().find(|o| o.id.to_bits() == id.to_bits()).cloned()).collect();
    Ok(Some(Environments::new(objects)))
}
