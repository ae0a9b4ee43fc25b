//! EXR headers that describe more than the file holds: refused with one clear message before
//! anything is allocated (an allocation of the claimed size would abort the process, and
//! this test with it), by the reader and by the CLI.

use shapecomp::io::exr::ChannelSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const SAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/sample/passes.exr");

/// The offset of the value of the header attribute `name` (of type `kind`) in `bytes`.
fn attribute_value(bytes: &[u8], name: &str, kind: &str) -> usize {
    let key = [name.as_bytes(), b"\0", kind.as_bytes(), b"\0"].concat();
    let at = bytes.windows(key.len()).position(|w| w == key.as_slice()).unwrap_or_else(|| panic!("no {name}"));
    at + key.len() + 4
}

/// The sample passes with the box2i attribute `name` set to `bounds` (xmin, ymin, xmax,
/// ymax), written to a file of its own.
fn with_box(name: &str, bounds: [i32; 4]) -> PathBuf {
    let mut bytes = std::fs::read(SAMPLE).unwrap();
    let at = attribute_value(&bytes, name, "box2i");
    for (i, v) in bounds.iter().enumerate() {
        bytes[at + 4 * i..at + 4 * i + 4].copy_from_slice(&v.to_le_bytes());
    }
    write(&format!("{name}-{}x{}", bounds[2], bounds[3]), &bytes)
}

fn write(name: &str, bytes: &[u8]) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("shapecomp-hostile-exr-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{name}.exr"));
    std::fs::write(&path, bytes).unwrap();
    path
}

/// `shapecomp recomposite PATH --modified <the sample's bumped normals> -o PATH.out.exr`.
fn recomposite(path: &Path) -> Output {
    let bumped = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/sample/bumped.exr");
    Command::new(env!("CARGO_BIN_EXE_shapecomp"))
        .arg("recomposite")
        .arg(path)
        .args(["--modified", bumped, "-o"])
        .arg(path.with_extension("out.exr"))
        .output()
        .unwrap()
}

/// The reader's error for `path`; the CLI's `recomposite` exits with status 1 and one error
/// line naming the file. (`info` reads the header alone: whether it refuses the file too
/// depends on what is damaged.)
fn refused(path: &PathBuf) -> String {
    let err = ChannelSet::read(path).expect_err("a damaged header was read").to_string();
    let out = recomposite(path);
    assert_eq!(out.status.code(), Some(1), "recomposite: {:?}", out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let errors: Vec<&str> = stderr.lines().filter(|l| !l.starts_with("shapecomp: note:")).collect();
    assert_eq!(errors.len(), 1, "recomposite printed: {stderr}");
    assert!(errors[0].contains(&*path.display().to_string()), "recomposite does not name the file: {stderr}");
    err
}

/// `shapecomp info` on `path`: (exit status, stdout, stderr).
fn info(path: &PathBuf) -> (Option<i32>, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_shapecomp")).arg("info").arg(path).output().unwrap();
    (out.status.code(), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

#[test]
fn the_sample_reads() {
    let set = ChannelSet::read(SAMPLE).unwrap();
    assert_eq!((set.width, set.height), (320, 240));
}

#[test]
fn a_data_window_of_ten_billion_pixels_is_refused() {
    let e = refused(&with_box("dataWindow", [0, 0, 99_999, 99_999]));
    assert!(e.contains("100000x100000") && e.contains("damaged"), "{e}");
}

#[test]
fn an_inverted_data_window_is_refused() {
    let e = refused(&with_box("dataWindow", [1_048_576, 0, 319, 239]));
    assert!(!e.is_empty());
}

#[test]
fn a_display_window_beyond_the_sample_budget_is_refused() {
    let e = refused(&with_box("displayWindow", [0, 0, 318, 65_534]));
    assert!(e.contains("319x65535") && e.contains("SHAPECOMP_MAX_SAMPLES"), "{e}");
}

#[test]
fn a_compressed_file_labelled_uncompressed_is_refused() {
    let mut bytes = std::fs::read(SAMPLE).unwrap();
    let at = attribute_value(&bytes, "compression", "compression");
    assert_ne!(bytes[at], 0, "the sample is compressed");
    bytes[at] = 0;
    let e = refused(&write("uncompressed-label", &bytes));
    assert!(e.contains("an uncompressed file") && e.contains("damaged"), "{e}");
}

#[test]
fn a_channel_name_with_control_characters_stays_on_one_line() {
    // The alpha channel renamed "ViewLayer.Combined.\r" and subsampled 2×: the reader's
    // error names the channel, and the CLI prints the carriage return escaped.
    let mut bytes = std::fs::read(SAMPLE).unwrap();
    let name = b"ViewLayer.Combined.A\0";
    let at = bytes.windows(name.len()).position(|w| w == name).expect("the alpha channel");
    bytes[at + name.len() - 2] = b'\r';
    let sampling = at + name.len() + 8;
    bytes[sampling..sampling + 4].copy_from_slice(&2i32.to_le_bytes());
    let path = write("control-character-name", &bytes);
    let e = refused(&path);
    assert!(e.contains("subsampled"), "{e}");
    let out = recomposite(&path);
    assert!(String::from_utf8_lossy(&out.stderr).contains("Combined.\\r"), "{out:?}");
}

#[test]
fn max_samples_sets_the_budget_of_the_cli() {
    // The sample (320×240, 38 channels: 2.9 Mi samples) under a budget of 1 Mi samples.
    let bumped = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/sample/bumped.exr");
    let out_file = std::env::temp_dir().join(format!("shapecomp-max-samples-{}.exr", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_shapecomp"))
        .args(["recomposite", SAMPLE, "--modified", bumped, "--max-samples", "1048576", "-o"])
        .arg(&out_file)
        .env_remove("SHAPECOMP_MAX_SAMPLES")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("1048576 samples"), "{stderr}");
    let out = Command::new(env!("CARGO_BIN_EXE_shapecomp"))
        .args(["recomposite", SAMPLE, "--modified", bumped, "--max-samples", "4000000", "-o"])
        .arg(&out_file)
        .output();
    assert!(out.unwrap().status.success());
    let _ = std::fs::remove_file(&out_file);
}

#[test]
fn a_zip_file_relabelled_pxr24_fails_at_once_on_its_ids() {
    // PXR24 decodes the ZIP chunks into garbage whose id pass holds ~42,000 distinct ids:
    // refused by the id limit before any fit (it used to fit for minutes).
    let mut bytes = std::fs::read(SAMPLE).unwrap();
    let at = attribute_value(&bytes, "compression", "compression");
    bytes[at] = 5; // PXR24_COMPRESSION
    let path = write("pxr24-label", &bytes);
    let out_file = path.with_extension("out.exr");
    let out = recomposite(&path);
    assert_eq!(out.status.code(), Some(1), "{out:?}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("ids to reconstruct, more than the limit of 10000"), "{stderr}");
    assert!(!out_file.exists());
}

#[test]
fn a_damaged_or_missing_chunk_is_named() {
    let bytes = std::fs::read(SAMPLE).unwrap();
    // `recomposite` fails with the reader's one line; `info` reads the header only, so it
    // still lists the file.
    let check = |name: &str, damaged: &[u8]| {
        let path = write(name, damaged);
        let e = ChannelSet::read(&path).expect_err("a damaged file was read").to_string();
        let out = recomposite(&path);
        assert_eq!(out.status.code(), Some(1), "{out:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        let errors: Vec<&str> = stderr.lines().filter(|l| !l.starts_with("shapecomp: note:")).collect();
        assert!(errors.len() == 1 && errors[0].contains(&e), "{stderr}");
        let info = Command::new(env!("CARGO_BIN_EXE_shapecomp")).arg("info").arg(&path).output().unwrap();
        assert!(info.status.success() && String::from_utf8_lossy(&info.stdout).contains("usable: yes"), "{info:?}");
        e
    };
    // A byte of the compressed data flipped a third of the way into the file.
    let mut flipped = bytes.clone();
    flipped[bytes.len() / 3] ^= 0x55;
    let e = check("flipped-chunk", &flipped);
    assert!(e.contains("part 0, chunk ") && e.contains("(scan lines from y = ") && e.contains("ZIP"), "{e}");
    // Cut in the middle: the first chunk that is not there.
    let e = check("truncated", &bytes[..bytes.len() / 2]);
    assert!(e.contains("chunk ") && e.contains("cannot be read"), "{e}");
}

#[test]
fn info_reads_the_header_only() {
    // Damaged pixels (a chunk cut off) do not stop `info`, which reads no pixel; a damaged
    // header still does.
    let bytes = std::fs::read(SAMPLE).unwrap();
    let (code, stdout, _) = info(&write("info-truncated", &bytes[..bytes.len() / 2]));
    assert_eq!(code, Some(0));
    assert!(stdout.contains("320x240") && stdout.contains("usable: yes (by the header"), "{stdout}");
    let (code, _, stderr) = info(&with_box("dataWindow", [0, 0, 99_999, 99_999]));
    assert_eq!(code, Some(1));
    assert!(stderr.contains("damaged") && stderr.trim().lines().count() == 1, "{stderr}");
}
