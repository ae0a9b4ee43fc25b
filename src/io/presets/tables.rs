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
    /// The space of the normal pass where the renderer fixes it and it is not the one a
    /// reader would assume (world with a camera): V-Ray's `VRayNormals` are camera space.
    /// `None`: the reader's rule (`--normal-space`, else world with a camera).
    pub normal_space: Option<NormalSpace>,
}

impl Preset {
    /// The candidates of a role (empty if the preset does not know it).
    pub fn sources(&self, role: Role) -> &'static [Source<'static>] {
        self.roles.iter().find(|(r, _)| *r == role).map_or(&[], |(_, s)| *s)
    }
}

use crate::core::frame::NormalSpace;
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
    normal_space: None,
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
    normal_space: None,
};

/// V-Ray render elements, 3ds Max names (`VRayRawLighting`) and Maya's (`rawLight`): the
/// raw (albedo-free) lighting and reflection with their filters. `VRaySpecular` (direct
/// highlights) is not part of the reflection term: it stays in the beauty as rendered.
/// `VRayNormals` are camera space.
pub static VRAY: Preset = Preset {
    name: "vray",
    description: "V-Ray render elements (VRayRawLighting/rawLight, VRayRawGlobalIllumination, VRayDiffuseFilter, \
                  VRayRawReflection with VRayReflectionFilter, VRayNormals in camera space, VRayRenderID)",
    roles: &[
        (Role::Beauty, &[L("RGB color"), L("")]),
        (Role::DiffuseDirect, &[L("VRayRawLighting"), L("rawLight")]),
        (Role::DiffuseIndirect, &[L("VRayRawGlobalIllumination"), L("VRayRawGI"), L("rawGI")]),
        (Role::DiffuseColor, &[L("VRayDiffuseFilter"), L("diffuse")]),
        (Role::GlossyDirect, &[L("VRayRawReflection"), L("rawReflection")]),
        (Role::GlossyColor, &[L("VRayReflectionFilter"), L("reflectionFilter")]),
        (Role::Normal, &[L("VRayNormals"), L("normals")]),
        (Role::Id, &[L("VRayRenderID"), L("VRayObjectID"), L("renderId"), L("objectId")]),
        (Role::Ao, &[L("VRayAO"), L("VRayExtraTex"), L("extraTex")]),
        (Role::Alpha, &[C("RGB color", "A"), C("", "A")]),
        (Role::Depth, &[L("VRayZDepth"), L("zDepth")]),
        (Role::Position, &[L("VRaySamplerInfo"), L("samplerInfo")]),
    ],
    normal_space: Some(NormalSpace::Camera),
};

/// RenderMan's LPE display channels: totals (the BSDF colour included) written as direct and
/// indirect passes, `albedo` to divide the diffuse by.
pub static RENDERMAN: Preset = Preset {
    name: "renderman",
    description: "RenderMan LPE channels (directDiffuse + indirectDiffuse over albedo, directSpecular + \
                  indirectSpecular, Nn, id, z, P)",
    roles: &[
        (Role::Beauty, &[L("Ci"), L("")]),
        (Role::DiffuseTotal, &[L("directDiffuse")]),
        (Role::DiffuseTotalIndirect, &[L("indirectDiffuse")]),
        (Role::DiffuseColor, &[L("albedo")]),
        (Role::ReflectionTotal, &[L("directSpecular")]),
        (Role::ReflectionTotalIndirect, &[L("indirectSpecular")]),
        (Role::Normal, &[L("Nn"), L("Nworld"), L("__Nworld")]),
        (Role::Id, &[L("id")]),
        (Role::Alpha, &[L("a"), C("Ci", "a"), C("Ci", "A"), C("", "A")]),
        (Role::Depth, &[L("z"), L("z_depth"), L("__depth")]),
        (Role::Position, &[L("P"), L("Pworld"), L("__Pworld")]),
    ],
    normal_space: None,
};

/// Redshift AOVs: the raw diffuse lighting and GI over the diffuse filter, the raw
/// reflections over their filter (totals as a fallback).
pub static REDSHIFT: Preset = Preset {
    name: "redshift",
    description: "Redshift AOVs (DiffuseLightingRaw + GIRaw over DiffuseFilter, ReflectionsRaw over \
                  ReflectionsFilter, N, ID, AO, Z, P)",
    roles: &[
        (Role::Beauty, &[L("Beauty"), L("")]),
        (Role::DiffuseDirect, &[L("DiffuseLightingRaw")]),
        (Role::DiffuseIndirect, &[L("GIRaw")]),
        (Role::DiffuseColor, &[L("DiffuseFilter")]),
        (Role::DiffuseTotal, &[L("DiffuseLighting")]),
        (Role::GlossyDirect, &[L("ReflectionsRaw")]),
        (Role::GlossyColor, &[L("ReflectionsFilter")]),
        (Role::ReflectionTotal, &[L("Reflections")]),
        (Role::Normal, &[L("N"), L("BumpNormals")]),
        (Role::Id, &[L("ID"), L("ObjectID")]),
        (Role::Ao, &[L("AO")]),
        (Role::Alpha, &[C("Beauty", "A"), C("", "A")]),
        (Role::Depth, &[L("Z")]),
        (Role::Position, &[L("P")]),
    ],
    normal_space: None,
};

/// Karma (Houdini Solaris) render vars: combined (total) diffuse and glossy reflection, the
/// diffuse and glossy albedos to divide them by, world-space N and P.
pub static KARMA: Preset = Preset {
    name: "karma",
    description: "Karma render vars (combineddiffuse over albedo, combinedglossyreflection over \
                  albedoglossyreflection, N, element, depth, P)",
    roles: &[
        (Role::Beauty, &[L("C"), L("")]),
        (Role::DiffuseTotal, &[L("combineddiffuse")]),
        (Role::DiffuseColor, &[L("albedo")]),
        (Role::ReflectionTotal, &[L("combinedglossyreflection")]),
        (Role::GlossyColor, &[L("albedoglossyreflection")]),
        (Role::Normal, &[L("N")]),
        (Role::Id, &[L("element"), L("primid")]),
        (Role::Ao, &[L("AO"), L("ao")]),
        (Role::Alpha, &[C("C", "A"), C("", "A")]),
        (Role::Depth, &[L("depth")]),
        (Role::Position, &[L("P")]),
    ],
    normal_space: None,
};

/// Octane render passes (as OctaneBlender names them): the diffuse and reflection totals,
/// which include their filters by default, over those filters.
pub static OCTANE: Preset = Preset {
    name: "octane",
    description: "Octane passes (OctDiff over OctDiffFilter, OctReflect over OctReflectFilter, \
                  OctShadingNormal, OctObjID, OctZDepth, OctPosition)",
    roles: &[
        (Role::Beauty, &[L("OctBeauty"), L("Combined"), L("")]),
        (Role::DiffuseTotal, &[L("OctDiff")]),
        (Role::DiffuseColor, &[L("OctDiffFilter")]),
        (Role::ReflectionTotal, &[L("OctReflect")]),
        (Role::GlossyColor, &[L("OctReflectFilter")]),
        (Role::Normal, &[L("OctShadingNormal"), L("OctSmoothNormal"), L("OctGeoNormal")]),
        (Role::Id, &[L("OctObjID"), L("OctMatID")]),
        (Role::Ao, &[L("OctAO")]),
        (Role::Alpha, &[C("OctBeauty", "A"), C("Combined", "A"), C("", "A")]),
        (Role::Depth, &[L("OctZDepth")]),
        (Role::Position, &[L("OctPosition")]),
    ],
    normal_space: None,
};

/// Every built-in preset, in detection priority order.
pub static PRESETS: &[&Preset] = &[&BLENDER, &ARNOLD, &VRAY, &RENDERMAN, &REDSHIFT, &KARMA, &OCTANE];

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
