//! `shapecomp edit` end to end on the embedded sample: emboss the normal pass, then
//! reshade it with `recomposite --modified` and check that pixels were reshaded.

use crate::sample_run::{ok, run, s, text, tmp, DIR};

/// The number before " reshaded" in recomposite's report.
fn reshaded(report: &str) -> usize {
    let line = report.lines().find(|l| l.contains("recomposited")).unwrap_or_else(|| panic!("{report}"));
    let before = &line[..line.find(" reshaded").unwrap_or_else(|| panic!("{line}"))];
    before.rsplit(' ').next().unwrap().parse().unwrap_or_else(|_| panic!("{line}"))
}

#[test]
fn embossed_sample_normals_are_reshaded_by_recomposite() {
    let d = tmp("edit-emboss");
    let passes = format!("{DIR}/passes.exr");
    let camera = format!("{DIR}/camera.json");
    let edited = d.join("embossed.exr");
    let printed = ok(&["edit", "emboss", &passes, "-o", s(&edited), "--beta", "0.6", "--camera", &camera]);
    assert!(printed.contains(s(&edited)), "{printed}");
    let out = d.join("out.exr");
    let report = ok(&[
        "recomposite",
        &passes,
        "--modified",
        s(&edited),
        "--camera",
        &camera,
        "--ids",
        "1",
        "--no-reflection",
        "-o",
        s(&out),
    ]);
    assert!(reshaded(&report) > 100, "{report}");
    assert!(out.exists());
}

#[test]
fn bump_and_smooth_write_normals_and_bad_parameters_fail() {
    let d = tmp("edit-tools");
    let passes = format!("{DIR}/passes.exr");
    let camera = format!("{DIR}/camera.json");
    for (tool, extra) in [("bump", ["--strength", "3"]), ("smooth", ["--radius", "2"])] {
        let out = d.join(format!("{tool}.exr"));
        let mut args = vec!["edit", tool, &passes, "-o", s(&out), "--camera", &camera];
        args.extend(extra);
        ok(&args);
        assert!(out.exists(), "{tool}");
    }
    let out = d.join("smooth_depth_layer.exr");
    ok(&["edit", "smooth", &passes, "-o", s(&out), "--camera", &camera, "--depth-layer", "ViewLayer.Depth"]);
    let o = run(&["edit", "smooth", &passes, "-o", s(&out), "--camera", &camera, "--depth-layer", "NoSuchLayer"]);
    assert_eq!(o.status.code(), Some(1));
    let o = run(&["edit", "emboss", &passes, "-o", s(&d.join("x.exr")), "--beta", "0", "--camera", &camera]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o.stderr).contains("beta"), "{}", text(&o.stderr));
}
