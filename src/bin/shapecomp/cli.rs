//! Command-line syntax (clap derive). Semantics live in the command modules.

use clap::{Args, Parser, Subcommand, ValueEnum};
use shapecomp::io::presets::MapSpec;
use std::path::PathBuf;

const ROLES_HELP: &str = "Roles for --map: beauty, diffuse_direct, diffuse_indirect, diffuse_color, diffuse (total), \
glossy_direct, glossy_indirect, glossy_color, reflection (total), normal, id, ao, reflection_occlusion, alpha, depth, \
position. A target is a layer (matched with any view-layer prefix: `MyAOV` finds `ViewLayer.MyAOV.X`), a \
comma-separated channel list (`Foo.R,Foo.G,Foo.B`), a single channel for one-channel roles, or `none`.";

const SEQUENCE_HELP: &str = "Frame sequences: put #### (or %04d) in the input and output paths and give --frames \
(1-10, 1-10x2, 1,3,5). Exit status: 0 ok, 1 error, 2 usage.";

#[derive(Debug, Parser)]
#[command(
    name = "shapecomp",
    version,
    about = "Change the apparent shape of rendered objects: reconstruct per-object lighting from render passes and \
             reshade an edited normal buffer.",
    after_help = SEQUENCE_HELP
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
    /// Most samples (pixels × channels read) one EXR file may expand to; a file whose header
    /// claims more is refused before anything is allocated (default 536870912, 2 GiB of
    /// floats; the environment variable SHAPECOMP_MAX_SAMPLES sets it too).
    #[arg(long, global = true, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub max_samples: Option<u64>,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Show a file's size, layers and channels, and how the channel preset maps them.
    Info(InfoArgs),
    /// Reconstruct per-id diffuse environments and save them (EXR with metadata).
    Reconstruct(ReconstructArgs),
    /// Reshade modified normals and recombine with the passes into a new beauty.
    Recomposite(RecompositeArgs),
    /// Run the embedded sample scene (Blender Cycles render) end to end and write previews.
    Demo(DemoArgs),
    /// Write LitSpheres (diffuse, reflection, combined) and raw reflection maps of saved
    /// environments as PNG.
    Preview(PreviewArgs),
    /// Edit the normal pass (emboss, bump, smooth) into an EXR for `recomposite --modified`.
    Edit(EditArgs),
    /// MatCaps (lit-sphere images): decompose one into two environments, or shade a normal
    /// buffer with one, its lighting rotated and its material edited.
    Matcap(MatcapArgs),
}

#[derive(Debug, Args)]
#[command(after_help = ROLES_HELP)]
pub struct InfoArgs {
    /// An EXR file (any layout).
    pub file: PathBuf,
    #[command(flatten)]
    pub mapping: MappingArgs,
}

/// How channels map onto the inputs.
#[derive(Debug, Args, Clone, Default)]
pub struct MappingArgs {
    /// Map a role onto a layer or channels: ROLE=LAYER, ROLE=CH1,CH2,CH3 or ROLE=none
    /// (repeatable; overrides the preset).
    #[arg(long = "map", value_name = "ROLE=TARGET")]
    pub map: Vec<MapSpec>,
    /// Channel preset (blender, arnold, vray, renderman, redshift, karma, octane; see
    /// docs/presets.md); detected from the channel names by default.
    #[arg(long, value_name = "NAME")]
    pub preset: Option<String>,
    /// Take the ids from this Cryptomatte type of the file (CryptoObject, CryptoMaterial,
    /// or its full name): each pixel's highest-ranked id; --ids then also takes names and
    /// globs of its manifest ('kettle*').
    #[arg(long, value_name = "TYPE")]
    pub cryptomatte: Option<String>,
}

#[derive(Debug, Args, Clone, Default)]
pub struct FrameArgs {
    /// Frames to process when paths hold a #### or %04d pattern: 1-10, 1-10x2, 1,3,5.
    #[arg(long, value_name = "LIST")]
    pub frames: Option<String>,
    /// Skip frames whose input files are missing (default: stop with an error).
    #[arg(long)]
    pub skip_missing: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CameraType {
    Perspective,
    Orthographic,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Space {
    World,
    Camera,
}

#[derive(Debug, Args, Clone, Default)]
pub struct CameraArgs {
    /// Camera JSON ({"type", "width", "height", "fov_x_deg" | "focal_mm"+"sensor_width_mm" |
    /// "ortho_scale", "camera_to_world": 16 numbers row-major}); may hold a frame pattern. An
    /// empty value is no camera (for job templates, whose arguments are fixed).
    #[arg(long, value_name = "CAM.json", conflicts_with_all = ["camera_type", "fov_x", "focal_mm", "ortho_scale"])]
    pub camera: Option<String>,
    /// Camera type when given by flags.
    #[arg(long, value_enum)]
    pub camera_type: Option<CameraType>,
    /// Horizontal field of view in degrees (perspective).
    #[arg(long, value_name = "DEG", conflicts_with = "focal_mm")]
    pub fov_x: Option<f64>,
    /// Focal length in mm (perspective, with --sensor-width-mm).
    #[arg(long, value_name = "MM")]
    pub focal_mm: Option<f64>,
    /// Sensor width in mm (with --focal-mm; default 36).
    #[arg(long, value_name = "MM", requires = "focal_mm")]
    pub sensor_width_mm: Option<f64>,
    /// View width in world units (orthographic).
    #[arg(long, value_name = "S")]
    pub ortho_scale: Option<f64>,
    /// Camera pose: 16 numbers, row-major 4x4, translation in the last column
    /// (space- or comma-separated). Default: identity.
    #[arg(long, value_name = "M", num_args = 1..=16, value_delimiter = ',', allow_negative_numbers = true)]
    pub camera_to_world: Option<Vec<f64>>,
    /// Space of the normal buffers. Default: world with a camera (Blender), camera without.
    #[arg(long, value_enum)]
    pub normal_space: Option<Space>,
}

#[derive(Debug, Args, Clone, Default)]
pub struct ModifiedArgs {
    /// EXR holding the modified normals (its normal pass, or --modified-layer); may hold a
    /// frame pattern.
    #[arg(long, value_name = "NORMALS.exr")]
    pub modified: Option<String>,
    /// Layer (or channels) holding the modified normals: in --modified if given, else in
    /// the passes file.
    #[arg(long, value_name = "LAYER")]
    pub modified_layer: Option<String>,
}

#[derive(Debug, Args, Clone)]
pub struct FitArgs {
    /// Reconstruct every id in the frame (default: the ids whose normals were edited).
    #[arg(long, conflicts_with = "ids")]
    pub all_ids: bool,
    /// Reconstruct these ids (comma-separated values of the id pass; with --cryptomatte also
    /// names or globs of its manifest: 'kettle*,table').
    #[arg(long, value_name = "ID,...", value_delimiter = ',', allow_negative_numbers = true)]
    pub ids: Vec<String>,
    /// SH order of the diffuse environments (0..=4).
    #[arg(long, default_value_t = 2, value_name = "L")]
    pub order: usize,
    /// Smoothness regularization lambda (default: the library's).
    #[arg(long, value_name = "LAMBDA")]
    pub regularization: Option<f64>,
    /// Relative feasibility tolerance of the envelope fit (default: the library's).
    #[arg(long, value_name = "TOL")]
    pub tolerance: Option<f64>,
    /// The diffuse fit: `least-squares` (the average lighting for each normal) or
    /// `envelope` (the thesis' QP: the closest environment above every pixel). Default: the
    /// library's (`least-squares`).
    #[arg(long, value_enum, value_name = "FORM")]
    pub diffuse_fit: Option<DiffuseFitArg>,
    /// Fit the diffuse light with the SH alone (the thesis), never with a directional light
    /// (a sun) beside it. By default an object whose light one direction dominates gets the
    /// light, and its edits change where the light reaches it and not in its shadow.
    #[arg(long)]
    pub no_directional_light: bool,
    /// Build each object's reflection map from its own pixels only (the thesis). By default
    /// the directions an object did not reflect take what the frame's other reconstructed
    /// objects reflected there unoccluded (read from the reflection occlusion pass; without
    /// that pass nothing is shared).
    #[arg(long)]
    pub no_shared_reflection: bool,
    /// Fit the passes as given, not balanced to the beauty (by default each id whose passes
    /// add up to its beauty is fitted on passes scaled per pixel by beauty / (diffuse +
    /// reflection): a denoised beauty's correction shared out over noisy passes).
    #[arg(long)]
    pub no_beauty_balance: bool,
    /// Most ids one frame's reconstruction takes on; a frame with more selected ids is
    /// refused before any fit (default 10000).
    #[arg(long, value_name = "N")]
    pub max_ids: Option<usize>,
    /// Do not reconstruct reflection environments (the reflection term stays as rendered).
    #[arg(long)]
    pub no_reflection: bool,
    /// Texels per face side of the reflection maps (default: from each object's footprint,
    /// 64 to 1024).
    #[arg(long, value_name = "N")]
    pub map_size: Option<usize>,
    /// Relative residual at which reflection hole filling stops (default: the library's).
    #[arg(long, value_name = "TOL")]
    pub hole_tolerance: Option<f32>,
    /// Reflection maps leave out the polygons with a corner whose reflection occlusion is
    /// below this, in [0, 1] (default: the library's; 0 keeps them all).
    #[arg(long, value_name = "ALPHA")]
    pub min_reflection_visibility: Option<f32>,
    /// Objects with fewer pixels than this get no reflection map: their reflection stays
    /// as rendered (default 256; 0 gives every object a map).
    #[arg(long, value_name = "N")]
    pub min_reflection_pixels: Option<usize>,
}

#[derive(Debug, Args)]
#[command(after_help = ROLES_HELP)]
pub struct ReconstructArgs {
    /// Passes EXR (may hold a frame pattern).
    pub passes: String,
    /// Output environments EXR (frame pattern with --frames).
    #[arg(short, long, value_name = "ENV.exr")]
    pub output: String,
    #[command(flatten)]
    pub modified: ModifiedArgs,
    #[command(flatten)]
    pub fit: FitArgs,
    #[command(flatten)]
    pub camera: CameraArgs,
    #[command(flatten)]
    pub mapping: MappingArgs,
    #[command(flatten)]
    pub frames: FrameArgs,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DiffuseFitArg {
    LeastSquares,
    Envelope,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DiffuseOcclusionArg {
    Ao,
    FitVisibility,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ReflectionOcclusionArg {
    Blend,
    Ignore,
    Residual,
    ResidualVisible,
    ResidualFit,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Default)]
pub enum OutPrecision {
    Half,
    #[default]
    Float,
}

#[derive(Debug, Args)]
#[command(after_help = ROLES_HELP)]
pub struct RecompositeArgs {
    /// Passes EXR (may hold a frame pattern).
    pub passes: String,
    /// Output EXR: RGBA at the top level (frame pattern with --frames).
    #[arg(short, long, value_name = "OUT.exr")]
    pub output: String,
    #[command(flatten)]
    pub modified: ModifiedArgs,
    /// Environments from `reconstruct` (default: reconstruct the edited ids first).
    #[arg(long, value_name = "ENV.exr")]
    pub environments: Option<String>,
    /// Also write an sRGB PNG preview of the result.
    #[arg(long, value_name = "OUT.png")]
    pub preview: Option<String>,
    /// Exposure of the preview in stops.
    #[arg(long, default_value_t = 0.0, value_name = "STOPS", allow_negative_numbers = true)]
    pub exposure: f32,
    /// Gain on the diffuse term.
    #[arg(long, default_value_t = 1.0, value_name = "K")]
    pub kd: f32,
    /// Gain on the reflection term.
    #[arg(long, default_value_t = 1.0, value_name = "K")]
    pub kr: f32,
    /// Misalignment angle epsilon of Eq. 5.4, in degrees: the angle between the original
    /// and modified reflection vectors at which the reconstructed reflection fully replaces
    /// the rendered one (default 0.9 = 0.005*pi rad).
    #[arg(long = "epsilon", default_value_t = 0.9, value_name = "DEG")]
    pub epsilon_deg: f32,
    /// How the reflection occlusion pass enters the reshaded reflection: `blend` (the
    /// thesis' Eq. 5.4: R0 + alphaR*(S*R(r~) - R0)), `ignore` (R0 + (S*R(r~) - R0)),
    /// `residual` (R0 + S*(R(r~) - R(r)): only the change of the environment moves, alphaR
    /// is not read), `residual-visible` (the residual's change weighted by alphaR, for a
    /// pass that gives the visible share of the glossy lobe) or `residual-fit` (the
    /// residual's change scaled by min(1, R0 / (S*R(r))), what the pixel shows of the map;
    /// alphaR is not read). Default: the library's (`residual-fit`).
    #[arg(long, value_enum, value_name = "FORM")]
    pub reflection_occlusion: Option<ReflectionOcclusionArg>,
    /// With the residual forms: the share (0 to 1) of what the reflection map
    /// does not hold at the rendered direction that stays where it was rendered; 0 replaces it
    /// by the lookup. Default: the library's (1).
    #[arg(long, value_name = "K")]
    pub residual_share: Option<f32>,
    /// Farthest pixel (0 to 64) from which an edited pixel's reflection is read off the
    /// rendered image, where the same object shows the edited reflected direction that close;
    /// 0 turns it off. Default: the library's (8).
    #[arg(long, value_name = "PIXELS")]
    pub transport_distance: Option<f32>,
    /// Keep the specular and diffuse colours as rendered where the normal changes, instead of
    /// scaling them by each object's fitted curve of colour over the angle to the view
    /// (Fresnel, the default).
    #[arg(long)]
    pub no_fresnel: bool,
    /// Let an edited normal catch light from below the rendered surface, instead of taking
    /// the diffuse light it would receive from above the surface's tangent plane only, and
    /// darkening a reflection whose edited direction sinks below that plane (bump shadowing,
    /// the default: `(1 + n·ñ)/2` of a uniform environment's diffuse light).
    #[arg(long)]
    pub no_bump_shadowing: bool,
    /// With --cryptomatte: leave edge pixels shared by several objects as recompositing
    /// shades them (as their highest-ranked object), instead of the blend of each object's
    /// change weighted by its coverage (the default).
    #[arg(long)]
    pub no_coverage_blend: bool,
    /// What scales the reshaded diffuse change: `ao` (the thesis' Eq. 5.3: the ambient
    /// occlusion pass) or `fit-visibility` (the pixel's visibility of the fitted lighting,
    /// min(1, L0 / D(n)); the AO pass is not read). Default: the library's.
    #[arg(long, value_enum, value_name = "FORM")]
    pub diffuse_occlusion: Option<DiffuseOcclusionArg>,
    /// Use the thesis' gamma form out = a*(kD*D~ + kR*R~)^(1/gamma) + (1-a)*I (for a
    /// display-encoded beauty) instead of the linear delta form.
    #[arg(long, value_name = "GAMMA")]
    pub gamma: Option<f32>,
    /// Sample precision of the output EXR.
    #[arg(long, value_enum, default_value_t = OutPrecision::Float)]
    pub precision: OutPrecision,
    #[command(flatten)]
    pub lighting: LightingArgs,
    #[command(flatten)]
    pub fit: FitArgs,
    #[command(flatten)]
    pub camera: CameraArgs,
    #[command(flatten)]
    pub mapping: MappingArgs,
    #[command(flatten)]
    pub frames: FrameArgs,
}

/// Edits of the reconstructed lighting (relighting): any of them reshades every pixel of
/// the reconstructed ids, with the modified normals where they are given.
#[derive(Debug, Args, Clone)]
pub struct LightingArgs {
    /// Turn the reconstructed lighting: degrees about the screen's vertical axis (yaw),
    /// horizontal axis (pitch) and view axis (roll), applied in that order (as `matcap
    /// render --rotate`).
    #[arg(long, value_name = "YAW,PITCH,ROLL", value_delimiter = ',', num_args = 1, allow_negative_numbers = true)]
    pub turn_lighting: Option<Vec<f32>>,
    /// Variance added to the reflection's lobe (rad^2, >= 0): the reflection maps blurred,
    /// a rougher look.
    #[arg(long, value_name = "DNU", allow_negative_numbers = true)]
    pub rougher: Option<f32>,
    /// Colour multiplying the diffuse term.
    #[arg(long, value_name = "R,G,B", value_delimiter = ',', num_args = 1)]
    pub diffuse_tint: Option<Vec<f32>>,
    /// Colour multiplying the reflection term.
    #[arg(long, value_name = "R,G,B", value_delimiter = ',', num_args = 1)]
    pub reflection_tint: Option<Vec<f32>>,
}

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Directory to write the results into (created if needed).
    #[arg(long, default_value = "shapecomp-demo", value_name = "DIR")]
    pub out: PathBuf,
    /// Read passes.exr, bumped.exr and camera.json from this directory instead of the copy
    /// embedded in the binary.
    #[arg(long, value_name = "DIR")]
    pub from: Option<PathBuf>,
    /// Exposure of the PNG previews in stops.
    #[arg(long, default_value_t = 0.0, value_name = "STOPS", allow_negative_numbers = true)]
    pub exposure: f32,
}

#[derive(Debug, Args)]
pub struct PreviewArgs {
    /// Environments EXR from `reconstruct` (or `demo`).
    #[arg(value_name = "ENV.exr")]
    pub environments: PathBuf,
    /// Directory to write the PNGs into (created if needed): idID_diffuse.png,
    /// idID_reflection.png, idID_combined.png and idID_map.png per id (reflection and map
    /// only for objects with a reflection map).
    #[arg(short, long, value_name = "DIR")]
    pub output: PathBuf,
    /// Side of the LitSphere images in pixels.
    #[arg(long, default_value_t = 256, value_name = "PIXELS")]
    pub size: usize,
    /// Preview these ids only (comma-separated; default: every id of the file).
    #[arg(long, value_name = "ID,...", value_delimiter = ',', allow_negative_numbers = true)]
    pub ids: Vec<f32>,
    /// Exposure of the PNGs in stops.
    #[arg(long, default_value_t = 0.0, value_name = "STOPS", allow_negative_numbers = true)]
    pub exposure: f32,
}

#[derive(Debug, Args)]
pub struct EditArgs {
    #[command(subcommand)]
    pub tool: EditTool,
}

/// What every editing tool takes.
#[derive(Debug, Args)]
pub struct EditCommon {
    /// Passes EXR holding the normals (and the depth, for smoothing).
    pub input: String,
    /// Output EXR: the edited normals, under the input's channel names.
    #[arg(short, long, value_name = "OUT.exr")]
    pub output: String,
    /// Layer (or channels) holding the normals to edit (default: the normal pass).
    #[arg(long, value_name = "NORMALS")]
    pub layer: Option<String>,
    #[command(flatten)]
    pub camera: CameraArgs,
    #[command(flatten)]
    pub mapping: MappingArgs,
}

#[derive(Debug, Subcommand)]
pub enum EditTool {
    /// n_z <- beta*n_z, renormalized: tilts normals away from the view axis, deepening the relief.
    #[command(after_help = ROLES_HELP)]
    Emboss(EmbossArgs),
    /// Perturb the normals by a fading ripple height field.
    #[command(after_help = ROLES_HELP)]
    Bump(BumpArgs),
    /// Cross-bilateral smoothing guided by the depth pass.
    #[command(after_help = ROLES_HELP)]
    Smooth(SmoothArgs),
}

impl EditTool {
    pub fn common(&self) -> &EditCommon {
        match self {
            EditTool::Emboss(a) => &a.common,
            EditTool::Bump(a) => &a.common,
            EditTool::Smooth(a) => &a.common,
        }
    }
}

#[derive(Debug, Args)]
pub struct EmbossArgs {
    #[command(flatten)]
    pub common: EditCommon,
    /// Factor on n_z, in (0, 1].
    #[arg(long, default_value_t = 0.5, value_name = "B")]
    pub beta: f32,
}

#[derive(Debug, Args)]
pub struct BumpArgs {
    #[command(flatten)]
    pub common: EditCommon,
    /// Ripple centre as fractions of the width and height (x,y; y down).
    #[arg(long, value_name = "X,Y", value_delimiter = ',', num_args = 2, default_values_t = [0.5, 0.5])]
    pub centre: Vec<f32>,
    /// Ripple wavelength in pixels.
    #[arg(long, default_value_t = 12.0, value_name = "PX")]
    pub wavelength: f32,
    /// Distance in pixels over which the ripple fades by 1/e.
    #[arg(long, default_value_t = 80.0, value_name = "PX")]
    pub fade: f32,
    /// Height scale (height units per pixel).
    #[arg(long, default_value_t = 2.0, value_name = "S", allow_negative_numbers = true)]
    pub strength: f32,
}

#[derive(Debug, Args)]
pub struct SmoothArgs {
    #[command(flatten)]
    pub common: EditCommon,
    /// Window radius in pixels.
    #[arg(long, default_value_t = 4, value_name = "PX")]
    pub radius: usize,
    /// Spatial sigma in pixels.
    #[arg(long, default_value_t = 2.0, value_name = "PX")]
    pub sigma_space: f32,
    /// Sigma of the relative depth difference.
    #[arg(long, default_value_t = 0.02, value_name = "REL")]
    pub sigma_depth: f32,
    /// Layer (or channel) holding the depth (default: the preset's depth pass; the same
    /// as --map depth=LAYER).
    #[arg(long, value_name = "LAYER")]
    pub depth_layer: Option<String>,
}

#[derive(Debug, Args)]
pub struct MatcapArgs {
    #[command(subcommand)]
    pub command: MatcapCommand,
}

#[derive(Debug, Subcommand)]
pub enum MatcapCommand {
    /// Split a MatCap into low- and high-frequency components, estimate each one's base colour,
    /// material variance and warp slope, and save the two environments (EXR).
    Decompose(MatcapDecomposeArgs),
    /// Shade a normal buffer with a MatCap (or a saved decomposition), with edits.
    Render(Box<MatcapRenderArgs>),
}

/// How a MatCap is decomposed.
#[derive(Debug, Args, Clone, Default)]
pub struct MatcapEstimateArgs {
    /// Region of interest for the high component's material variance, pixels of the MatCap:
    /// X0,Y0,X1,Y1 (half-open). Default: found automatically (the sharpest feature).
    #[arg(long, value_name = "X0,Y0,X1,Y1", value_delimiter = ',', num_args = 1)]
    pub roi: Option<Vec<usize>>,
    /// Estimate the variance from the image (`intensity`: sharp point or line lights) or from
    /// its derivative across the sphere (`derivative`: sharp-edged lights).
    #[arg(long, value_enum, default_value_t = MatcapSignal::Intensity)]
    pub signal: MatcapSignal,
    /// The low component's material variance (rad^2) instead of estimating it.
    #[arg(long, value_name = "NU")]
    pub low_variance: Option<f32>,
    /// The high component's material variance (rad^2) instead of estimating it.
    #[arg(long, value_name = "NU")]
    pub high_variance: Option<f32>,
    /// Texels per face of both maps (default: matched to the MatCap's resolution).
    #[arg(long, value_name = "N")]
    pub map_size: Option<usize>,
    /// Side of the coarse sphere the low/high separation runs on (default 64).
    #[arg(long, value_name = "N")]
    pub grid: Option<usize>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ValueEnum)]
pub enum MatcapSignal {
    #[default]
    Intensity,
    Derivative,
}

#[derive(Debug, Args)]
pub struct MatcapDecomposeArgs {
    /// The MatCap: a square PNG (sRGB, decoded to linear) or EXR (R, G, B; linear).
    pub matcap: String,
    /// Output EXR holding both environments and their parameters.
    #[arg(short, long, value_name = "OUT.exr")]
    pub output: String,
    /// Also write a PNG: the MatCap with the region used, the two components, and the two
    /// maps (front and back faces) times their base colours.
    #[arg(long, value_name = "PREVIEW.png")]
    pub preview: Option<String>,
    #[command(flatten)]
    pub estimate: MatcapEstimateArgs,
}

#[derive(Debug, Args, Clone, Default)]
pub struct MatcapRenderArgs {
    /// The MatCap (PNG or EXR, decomposed on the fly) or a decomposition saved by `matcap
    /// decompose` (EXR).
    #[arg(long, value_name = "FILE")]
    pub matcap: String,
    /// The high component from another MatCap or decomposition (mixing two MatCaps).
    #[arg(long, value_name = "FILE")]
    pub high_from: Option<String>,
    /// Another material for the pixels of one id: ID=FILE (repeatable; with --ids-layer). The
    /// material edits apply to every material.
    #[arg(long = "material", value_name = "ID=FILE")]
    pub materials: Vec<String>,
    /// EXR holding the normals (camera space, or world space with a camera).
    #[arg(long, value_name = "NORMALS.exr")]
    pub normals: String,
    /// Layer (or channels) of the normals (default: the file's normal pass).
    #[arg(long, value_name = "LAYER")]
    pub normal_layer: Option<String>,
    /// Channel (or one-channel layer) of the normals file holding the ids for --material.
    #[arg(long, value_name = "CHANNEL")]
    pub ids_layer: Option<String>,
    /// Channel (or one-channel layer) of the normals file holding ambient occlusion, which
    /// multiplies both components.
    #[arg(long, value_name = "CHANNEL")]
    pub ao_layer: Option<String>,
    /// A colour texture (PNG or EXR, the size of the normals) multiplying the low component.
    #[arg(long, value_name = "FILE")]
    pub texture: Option<String>,
    /// A colour texture multiplying the high component.
    #[arg(long, value_name = "FILE")]
    pub high_texture: Option<String>,
    /// Output image: EXR (linear, R G B) or PNG (sRGB).
    #[arg(short, long, value_name = "OUT")]
    pub output: String,
    /// Rotate the lighting: degrees about the screen's vertical axis (yaw), horizontal axis
    /// (pitch) and view axis (roll), applied in that order.
    #[arg(long, value_name = "YAW,PITCH,ROLL", value_delimiter = ',', num_args = 1, allow_negative_numbers = true)]
    pub rotate: Option<Vec<f32>>,
    /// Variance added to the high component (rad^2): > 0 rougher (blur, flatter warp), < 0
    /// shinier (steeper warp only).
    #[arg(long, value_name = "DNU", allow_negative_numbers = true, default_value_t = 0.0)]
    pub rougher: f32,
    /// Variance added to the low component (rad^2).
    #[arg(long, value_name = "DNU", allow_negative_numbers = true, default_value_t = 0.0)]
    pub low_rougher: f32,
    /// Intensity of the low component, relative to the MatCap's.
    #[arg(long, value_name = "G", default_value_t = 1.0)]
    pub low_gain: f32,
    /// Intensity of the high component.
    #[arg(long, value_name = "G", default_value_t = 1.0)]
    pub high_gain: f32,
    /// Base colour edits, HUE(degrees),SATURATION(factor),VALUE(factor), of the low component.
    #[arg(long, value_name = "H,S,V", value_delimiter = ',', num_args = 1, allow_negative_numbers = true)]
    pub low_hsv: Option<Vec<f32>>,
    /// The same for the high component.
    #[arg(long, value_name = "H,S,V", value_delimiter = ',', num_args = 1, allow_negative_numbers = true)]
    pub high_hsv: Option<Vec<f32>>,
    /// Silhouette boost of the low component: THETA0(degrees),ALPHA1,M1.
    #[arg(long, value_name = "T0,A1,M1", value_delimiter = ',', num_args = 1, allow_negative_numbers = true)]
    pub low_silhouette: Option<Vec<f32>>,
    /// Silhouette boost of the high component.
    #[arg(long, value_name = "T0,A1,M1", value_delimiter = ',', num_args = 1, allow_negative_numbers = true)]
    pub high_silhouette: Option<Vec<f32>>,
    /// Shade every pixel from the maps. By default a buffer larger than 512 × 512 is read from
    /// a table of each material's shading over the sphere of normals, built once for the
    /// call (about 4× faster at 1080p; within 1 % of the peak of the exact shading).
    #[arg(long)]
    pub exact: bool,
    #[command(flatten)]
    pub estimate: MatcapEstimateArgs,
    #[command(flatten)]
    pub camera: CameraArgs,
}
