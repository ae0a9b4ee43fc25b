//! Channel presets: which renderer channels feed which input ("role") of the frame model.
//!
//! A preset is *data*: a table from [`Role`] to candidate layer names, tried in order. A
//! layer name matches a layer path of the file exactly or after any prefix (`DiffDir`
//! matches `DiffDir` and `ViewLayer.DiffDir`), so view-layer prefixes need no entry; the
//! channels inside the layer are found by the role's [`Kind`] (`R,G,B(,A)` for colours,
//! `X,Y,Z` or `R,G,B` for vectors, one of `V X Z R Y A` for scalars), as Blender writes them.
//! When a name matches under several prefixes (two view layers), the prefix of the beauty
//! is preferred, so one frame's passes come from one view layer.
//!
//! The user's explicit mapping ([`MapSpec`], CLI `--map role=LAYER` or
//! `--map role=chan1,chan2,chan3`) overrides the preset role by role; `role=none` drops
//! a role.
//!
//! Layout: [`Role`] and [`Kind`] (the inputs and their channel shapes) in `roles`, the
//! built-in [`Preset`] tables in `tables`, and matching a file against them
//! ([`detect`], [`resolve`]) in `matching`.

mod matching;
mod roles;
mod tables;

pub use matching::{detect, is_usable, match_preset, resolve, resolve_target, Binding, MapSpec, Mapping, Origin};
pub use roles::{Kind, Role};
pub use tables::{preset, Preset, Source, ARNOLD, BLENDER, PRESETS};
