//! The C header and library from C and C++.
//!
//! - `examples/c/recomposite_sphere.c` is compiled with `-std=c99 -Wall -Wextra -Werror
//!   -pedantic` against `include/` and the cdylib this test run built, and run; once more
//!   with `-fsanitize=address,undefined` (leak checking on).
//! - A C11 file generated here from Rust's own `size_of`/`align_of`/`offset_of!` and
//!   constant values `_Static_assert`s that C sees the same layout and numbers.
//! - The header compiles as C++11 (`-Wall -Wextra -Werror -pedantic -fsyntax-only`).
//!
//! The library is found next to this test's executable: `<target>/<profile>/deps/` (where
//! cargo puts the cdylib it builds for the test run), else `<target>/<profile>/`; if
//! neither holds it, `cargo build --lib` is run for that profile. The programs are linked
//! with an rpath to that directory and run with `LD_LIBRARY_PATH` set too. The compilers
//! are `$CC` (default `cc`) and `$CXX` (default `c++`); a missing one fails the test with a
//! message (nothing is skipped). A missing sanitizer runtime is reported on stderr and does
//! not fail the run unless `SHAPECOMP_REQUIRE_SANITIZERS=1`.

use shapecomp::abi::*;
use std::io::Write;
use std::mem::{align_of, offset_of, size_of};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn work_dir() -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("c_example");
    std::fs::create_dir_all(&d).expect("cannot create the test's scratch directory");
    d
}

fn lib_file_name() -> String {
    format!("{}shapecomp{}", std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX)
}

/// The directory holding the cdylib of this build (see the module docs).
fn lib_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current_exe");
    let deps = exe.parent().expect("test executable has a directory").to_path_buf();
    let profile_dir = deps.parent().expect("deps has a parent").to_path_buf();
    let name = lib_file_name();
    for dir in [&deps, &profile_dir] {
        if dir.join(&name).is_file() {
            return dir.clone();
        }
    }
    let profile = profile_dir.file_name().and_then(|p| p.to_str()).unwrap_or("debug");
    let profile = if profile == "debug" { "dev" } else { profile };
    let target_dir = profile_dir.parent().expect("profile dir has a parent");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let status = Command::new(&cargo)
        .args(["build", "--lib", "--profile", profile])
        .env("CARGO_TARGET_DIR", target_dir)
        .current_dir(root())
        .status()
        .unwrap_or_else(|e| panic!("{name} was not built and `{cargo} build --lib` could not start: {e}"));
    assert!(status.success(), "{name} was not built and `{cargo} build --lib --profile {profile}` failed");
    for dir in [&deps, &profile_dir] {
        if dir.join(&name).is_file() {
            return dir.clone();
        }
    }
    panic!("{name} not found in {} or {} even after `cargo build --lib`", deps.display(), profile_dir.display());
}

fn compiler(var: &str, default: &str) -> String {
    std::env::var(var).unwrap_or_else(|_| default.to_string())
}

fn run(cmd: &mut Command, what: &str) -> Output {
    cmd.output().unwrap_or_else(|e| panic!("{what}: cannot run {:?}: {e}", cmd.get_program()))
}

#[track_caller]
fn assert_ok(out: &Output, what: &str) {
    assert!(
        out.status.success(),
        "{what} failed ({}):\n--- stdout\n{}\n--- stderr\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Compiles the C example into `exe` with extra flags; returns the compiler's output.
fn build_example(exe: &Path, extra: &[&str]) -> Output {
    let lib = lib_dir();
    let cc = compiler("CC", "cc");
    let mut cmd = Command::new(&cc);
    cmd.args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-g"])
        .args(extra)
        .arg("-I")
        .arg(root().join("include"))
        .arg(root().join("examples/c/recomposite_sphere.c"))
        .arg("-o")
        .arg(exe)
        .arg("-L")
        .arg(&lib)
        .arg("-lshapecomp")
        .arg(format!("-Wl,-rpath,{}", lib.display()))
        .arg("-lm");
    run(&mut cmd, &format!("compiling the C example with {cc}"))
}

fn run_example(exe: &Path, envs: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(exe);
    cmd.env("LD_LIBRARY_PATH", lib_dir());
    for (k, v) in envs {
        cmd.env(k, v);
    }
    run(&mut cmd, "running the C example")
}

#[test]
fn c99_example_builds_and_runs() {
    let exe = work_dir().join("recomposite_sphere");
    assert_ok(&build_example(&exe, &[]), "compiling examples/c/recomposite_sphere.c (-std=c99 -pedantic -Werror)");
    let out = run_example(&exe, &[]);
    assert_ok(&out, "examples/c/recomposite_sphere");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("untouched pixels differing from the beauty: 0"), "{stdout}");
    assert!(stdout.contains("matcap round trip: largest error"), "{stdout}");
    assert!(stdout.trim_end().ends_with("OK"), "{stdout}");
}

#[test]
fn example_is_clean_under_address_and_undefined_behaviour_sanitizers() {
    let exe = work_dir().join("recomposite_sphere_asan");
    let flags = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"];
    let built = build_example(&exe, &flags);
    if !built.status.success() {
        let stderr = String::from_utf8_lossy(&built.stderr);
        let missing_runtime = stderr.contains("asan") || stderr.contains("ubsan") || stderr.contains("sanitizer");
        if missing_runtime && std::env::var("SHAPECOMP_REQUIRE_SANITIZERS").as_deref() != Ok("1") {
            // Written to the real stderr (not captured by the test harness) so it is seen.
            let _ = writeln!(
                std::io::stderr(),
                "\nWARNING c_example: the sanitizer runtime is missing, the ASan/UBSan run of the C example \
                 DID NOT HAPPEN (install libasan/libubsan for your compiler; set \
                 SHAPECOMP_REQUIRE_SANITIZERS=1 to make this an error):\n{stderr}"
            );
            return;
        }
        assert_ok(&built, "compiling the C example with -fsanitize=address,undefined");
    }
    let out = run_example(
        &exe,
        &[
            ("ASAN_OPTIONS", "detect_leaks=1:abort_on_error=0:exitcode=23"),
            ("UBSAN_OPTIONS", "print_stacktrace=1:halt_on_error=1"),
        ],
    );
    assert_ok(&out, "the C example under ASan/UBSan");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("runtime error") && !stderr.contains("Sanitizer"), "sanitizer report:\n{stderr}");
}

/// (C name, size, alignment, [(field, offset)]) of a struct, from Rust.
type Layout = (&'static str, usize, usize, Vec<(&'static str, usize)>);

macro_rules! layout {
    ($t:ident { $($f:ident),* $(,)? }) => {
        (stringify!($t), size_of::<$t>(), align_of::<$t>(), vec![$((stringify!($f), offset_of!($t, $f))),*])
    };
}

fn layouts() -> Vec<Layout> {
    vec![
        layout!(ShapecompImage { data, width, height, row_stride_bytes, channels, format }),
        layout!(ShapecompMutImage { data, width, height, row_stride_bytes, channels, format }),
        layout!(ShapecompCamera {
            struct_size,
            projection,
            width,
            height,
            fov_x_radians,
            ortho_scale,
            camera_to_world
        }),
        layout!(ShapecompFrame {
            struct_size,
            diffuse_form,
            reflection_form,
            normal_space,
            beauty,
            diffuse,
            diffuse_color,
            reflection,
            reflection_color,
            normal,
            id,
            ao,
            reflection_occlusion,
            alpha,
            depth,
            camera,
        }),
        layout!(ShapecompReconstructOptions {
            struct_size,
            sh_order,
            regularization,
            tolerance,
            min_fit_normal_length,
            id_selection,
            ids,
            id_count,
            reflection,
            map_size,
            hole_fill_tolerance,
            eta,
            seam_blur_sigma,
            min_reflection_visibility,
            diffuse_fit,
            beauty_balance,
            max_ids,
            min_reflection_pixels,
            directional_light,
            shared_reflection,
            reserved,
        }),
        layout!(ShapecompObjectInfo { id, sh_order, pixels, active_constraints, max_violation, rms_residual }),
        layout!(ShapecompRecompositeParams {
            struct_size,
            k_diffuse,
            k_reflection,
            composition,
            gamma,
            epsilon,
            reflection_occlusion,
            diffuse_occlusion,
            residual_share,
            transport_distance,
            fresnel,
            bump_shadowing
        }),
        layout!(ShapecompRecompositeReport {
            recomposited,
            reshaded,
            edited_without_environment,
            invalid_modified_normal,
            masked,
            diffuse_fallback,
            reflection_fallback
        }),
        layout!(ShapecompMatcapOptions {
            struct_size,
            grid,
            signal,
            windows,
            min_window_pixels,
            roi_x0,
            roi_y0,
            roi_x1,
            roi_y1,
            low_variance,
            high_variance,
            map_size
        }),
        layout!(ShapecompMatcapEdit {
            struct_size,
            gain,
            hue_degrees,
            saturation,
            value,
            variance_change,
            silhouette,
            silhouette_theta0_radians,
            silhouette_alpha1,
            silhouette_m1
        }),
        layout!(ShapecompMatcapRenderParams { struct_size, rotation, ao, low_texture, high_texture }),
        layout!(ShapecompMatcapBinding { material, id }),
        layout!(ShapecompMatcapComponentInfo {
            base_color,
            base_pixel,
            variance,
            slope,
            map_size,
            variance_source,
            signature_case,
            estimate_roi,
            estimate_pixel,
            estimate_window,
            blind_texels,
            estimate_used_pixels,
            estimate_discarded_pixels
        }),
        layout!(ShapecompMatcapInfo { matcap_size, low, high }),
        layout!(ShapecompMatcapRenderReport { shaded, skipped }),
    ]
}

macro_rules! constants {
    ($($c:ident),* $(,)?) => { vec![$((stringify!($c), u64::from($c))),*] };
}

fn constants() -> Vec<(&'static str, u64)> {
    constants!(
        SHAPECOMP_ABI_VERSION,
        SHAPECOMP_FORMAT_F32,
        SHAPECOMP_PROJECTION_ORTHOGRAPHIC,
        SHAPECOMP_PROJECTION_PERSPECTIVE,
        SHAPECOMP_SHADING_FORM_TOTAL,
        SHAPECOMP_SHADING_FORM_SPLIT,
        SHAPECOMP_NORMAL_SPACE_CAMERA,
        SHAPECOMP_NORMAL_SPACE_WORLD,
        SHAPECOMP_IDS_EDITED,
        SHAPECOMP_IDS_ALL,
        SHAPECOMP_IDS_LIST,
        SHAPECOMP_COMPOSITION_LINEAR,
        SHAPECOMP_COMPOSITION_GAMMA,
        SHAPECOMP_REFLECTION_OCCLUSION_BLEND,
        SHAPECOMP_REFLECTION_OCCLUSION_IGNORE,
        SHAPECOMP_REFLECTION_OCCLUSION_RESIDUAL,
        SHAPECOMP_REFLECTION_OCCLUSION_RESIDUAL_VISIBLE,
        SHAPECOMP_REFLECTION_OCCLUSION_RESIDUAL_FIT,
        SHAPECOMP_DIFFUSE_FIT_LEAST_SQUARES,
        SHAPECOMP_DIFFUSE_FIT_UPPER_ENVELOPE,
        SHAPECOMP_DIFFUSE_OCCLUSION_AMBIENT,
        SHAPECOMP_DIFFUSE_OCCLUSION_FIT_VISIBILITY,
        SHAPECOMP_MATCAP_SIGNAL_INTENSITY,
        SHAPECOMP_MATCAP_SIGNAL_DERIVATIVE,
        SHAPECOMP_MATCAP_COMPONENT_LOW,
        SHAPECOMP_MATCAP_COMPONENT_HIGH,
        SHAPECOMP_MATCAP_VARIANCE_ESTIMATED,
        SHAPECOMP_MATCAP_VARIANCE_GIVEN,
        SHAPECOMP_MATCAP_VARIANCE_LAMBERTIAN,
        SHAPECOMP_MATCAP_SIGNATURE_NONE,
        SHAPECOMP_MATCAP_SIGNATURE_MINIMUM,
        SHAPECOMP_MATCAP_SIGNATURE_INFLECTION,
        SHAPECOMP_MATCAP_SIGNATURE_WIDEST,
        SHAPECOMP_MATCAP_SIGNATURE_DEGENERATE,
        SHAPECOMP_MATCAP_MAX_SIZE,
        SHAPECOMP_MATCAP_MAX_GRID,
        SHAPECOMP_STATUS_OK,
        SHAPECOMP_STATUS_NULL_ARGUMENT,
        SHAPECOMP_STATUS_INVALID_BUFFER,
        SHAPECOMP_STATUS_SIZE_MISMATCH,
        SHAPECOMP_STATUS_TOO_FEW_CHANNELS,
        SHAPECOMP_STATUS_MISSING_BUFFER,
        SHAPECOMP_STATUS_NON_FINITE,
        SHAPECOMP_STATUS_INVALID_PARAMETER,
        SHAPECOMP_STATUS_CAMERA,
        SHAPECOMP_STATUS_SOLVER,
        SHAPECOMP_STATUS_IO,
        SHAPECOMP_STATUS_FORMAT,
        SHAPECOMP_STATUS_BUFFER_TOO_SMALL,
        SHAPECOMP_STATUS_UNKNOWN_ENUM,
        SHAPECOMP_STATUS_ALIASED_BUFFER,
        SHAPECOMP_STATUS_PANIC,
    )
}

#[test]
fn c_sees_the_same_struct_layouts_and_constants_as_rust() {
    let mut c = String::from(
        "/* Generated by tests/abi/c_example.rs from Rust's size_of/align_of/offset_of!. */\n\
         #include <stddef.h>\n#include \"shapecomp.h\"\n\n",
    );
    for (name, size, align, fields) in layouts() {
        c += &format!("_Static_assert(sizeof({name}) == {size}, \"sizeof({name}) differs from Rust ({size})\");\n");
        c += &format!(
            "_Static_assert(_Alignof({name}) == {align}, \"_Alignof({name}) differs from Rust ({align})\");\n"
        );
        for (field, offset) in fields {
            c += &format!(
                "_Static_assert(offsetof({name}, {field}) == {offset}, \"offsetof({name}, {field}) differs from Rust ({offset})\");\n"
            );
        }
    }
    for (name, value) in constants() {
        c += &format!("_Static_assert({name} == {value}u, \"{name} differs from Rust ({value})\");\n");
    }
    let file = work_dir().join("layout_check.c");
    std::fs::write(&file, c).unwrap();
    let cc = compiler("CC", "cc");
    let out = run(
        Command::new(&cc)
            .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-pedantic", "-fsyntax-only", "-I"])
            .arg(root().join("include"))
            .arg(&file),
        "compiling the layout check",
    );
    assert_ok(&out, &format!("the C11 _Static_assert layout check ({})", file.display()));
}

#[test]
fn header_compiles_as_cpp11() {
    let file = work_dir().join("header_check.cpp");
    std::fs::write(
        &file,
        "#include \"shapecomp.h\"\n\
         static_assert(sizeof(ShapecompImage) == sizeof(ShapecompMutImage), \"image descriptors\");\n\
         int main() {\n\
         \x20   ShapecompFrame frame;\n\
         \x20   ShapecompStatus s = shapecomp_frame_default(&frame);\n\
         \x20   ShapecompEnvironments* envs = nullptr;\n\
         \x20   shapecomp_environments_free(envs);\n\
         \x20   ShapecompMatcapOptions options;\n\
         \x20   ShapecompMatcapEdit edit;\n\
         \x20   ShapecompMatcapRenderParams params;\n\
         \x20   s = shapecomp_matcap_options_default(&options);\n\
         \x20   s = shapecomp_matcap_edit_default(&edit);\n\
         \x20   s = shapecomp_matcap_render_params_default(&params);\n\
         \x20   ShapecompMatcap* matcap = nullptr;\n\
         \x20   ShapecompMatcapMaterial* material = nullptr;\n\
         \x20   ShapecompMatcapBinding binding = {material, 1.0f};\n\
         \x20   ShapecompMatcapInfo info;\n\
         \x20   (void)binding;\n\
         \x20   (void)shapecomp_matcap_info(matcap, &info);\n\
         \x20   shapecomp_matcap_material_free(material);\n\
         \x20   shapecomp_matcap_free(matcap);\n\
         \x20   return s == SHAPECOMP_STATUS_OK ? 0 : 1;\n\
         }\n",
    )
    .unwrap();
    let cxx = compiler("CXX", "c++");
    let out = run(
        Command::new(&cxx)
            .args(["-std=c++11", "-Wall", "-Wextra", "-Werror", "-pedantic", "-fsyntax-only", "-I"])
            .arg(root().join("include"))
            .arg(&file),
        "compiling the header as C++",
    );
    assert_ok(&out, "the header as C++11");
}
