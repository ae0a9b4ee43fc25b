//! The built-in presets as data: per renderer, each role's candidate layer names.

use super::roles::Role;
use crate::core::error::{Error, Result};
use std::fmt;

/// Where a preset looks for a role.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source<'a> {
    /// A layer (matched with any prefix); channels by the role's [`Kind`](super::Kind). `""` is the
    /// top level (`R`, `G`, `B`, `A`).
    Layer(&'a str),
    /// One channel of a layer, e.g. `Channel("Combined", "A")` for the beauty's alpha.
    Channel(&'a str, &'a str),
}

impl fmt::Display for Source<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Source::Layer("") => f.write_str("top-level R,G,B"),
            Source::Layer(l) => f.write_str(l),
            Source::Channel("", c) => write!(f, "top-level {c}"),
            Source::Channel(l, c) => write!(f, "{l}.{c}"),
        }
    }
}

/// A named table from roles to candidate sources.
#[derive(Debug)]
pub struct Preset {
    pub name: &'static str,
    pub description: &'static str,
    pub roles: &'static [(Role, &'static [Source<'static>])],
}

impl Preset {
    /// The candidates of a role (empty if the preset does not know it).
    pub fn sources(&self, role: Role) -> &'static [Source<'static>] {
        self.roles.iter().find(|(r, _)| *r == role).map_or(&[], |(_, s)| *s)
    }
}

use Source::{Channel as C, Layer as L};

/// Blender Cycles: short pass names (compositor File Output, `DiffDir`) and the long names
/// of the render result (`Diffuse Direct`), with or without a view-layer prefix.
pub static BLENDER: Preset = Preset {
    name: "blender",
    description: "Blender Cycles passes (DiffDir/Diffuse Direct, ..., with or without a view-layer prefix)",
    roles: &[
        (Role::Beauty, &[L("Combined"), L("Image"), L("")]),
        (Role::DiffuseDirect, &[L("DiffDir"), L("Diffuse Direct")]),
        (Role::DiffuseIndirect, &[L("DiffInd"), L("Diffuse Indirect")]),
        (Role::DiffuseColor, &[L("DiffCol"), L("Diffuse Color")]),
        (Role::GlossyDirect, &[L("GlossDir"), L("Glossy Direct")]),
        (Role::GlossyIndirect, &[L("GlossInd"), L("Glossy Indirect")]),
        (Role::GlossyColor, &[L("GlossCol"), L("Glossy Color")]),
        (Role::Normal, &[L("Normal")]),
        (Role::Id, &[L("IndexOB"), L("Object Index"), L("IndexMA"), L("Material Index")]),
        (Role::Ao, &[L("AO"), L("Ambient Occlusion")]),
        (Role::ReflectionOcclusion, &[L("ReflOcc"), L("ReflectionOcclusion"), L("Reflection Occlusion")]),
        (Role::Alpha, &[L("Alpha"), C("Combined", "A"), C("Image", "A"), C("", "A")]),
        (Role::Depth, &[L("Depth")]),
        (Role::Position, &[L("Position")]),
    ],
};

/// Arnold AOV names: `diffuse` and `specular` are total contributions (albedo included),
/// divided by `diffuse_albedo` / `specular_albedo`.
pub static ARNOLD: Preset = Preset {
    name: "arnold",
    description: "Arnold AOVs (diffuse/specular totals with diffuse_albedo/specular_albedo, N, ID, Z, P)",
    roles: &[
        (Role::Beauty, &[L("RGBA"), L("beauty"), L("")]),
        (Role::DiffuseTotal, &[L("diffuse")]),
        (Role::DiffuseColor, &[L("diffuse_albedo")]),
        (Role::ReflectionTotal, &[L("specular")]),
        (Role::GlossyColor, &[L("specular_albedo")]),
        (Role::Normal, &[L("N")]),
        (Role::Id, &[L("ID"), L("id")]),
        (Role::Ao, &[L("AO"), L("ao")]),
        (Role::ReflectionOcclusion, &[L("ReflOcc"), L("reflection_occlusion")]),
        (Role::Alpha, &[L("opacity"), C("RGBA", "A"), C("", "A")]),
        (Role::Depth, &[L("Z")]),
        (Role::Position, &[L("P")]),
    ],
};

/// Every built-in preset, in detection priority order.
pub static PRESETS: &[&Preset] = &[&BLENDER, &ARNOLD];

/// A built-in preset by name.
pub fn preset(name: &str) -> Result<&'static Preset> {
    PRESETS.iter().copied().find(|p| p.name.eq_ignore_ascii_case(name)).ok_or_else(|| {
        Error::invalid_parameter(
            "preset",
            format!(
                "unknown preset '{name}' (known: {})",
                PRESETS.iter().map(|p| p.name).collect::<Vec<_>>().join(", ")
            ),
        )
    })
}
