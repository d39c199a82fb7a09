//! The `monocatch` command as a shell pipeline sees it.

use std::io::Read;
use std::process::{Command, Stdio};

/// A reader that stops early (`monocatch detect … | head -1`) ends the command quietly: exit
/// status 0 and nothing on standard error, instead of a broken-pipe error.
#[test]
fn a_reader_that_stops_early_is_not_an_error() {
    let dir = std::env::temp_dir().join(format!("monocatch-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let image = dir.join("grey.pgm");
    let mut pgm = b"P5 64 48 255\n".to_vec();
    pgm.extend(std::iter::repeat_n(128u8, 64 * 48));
    std::fs::write(&image, pgm).unwrap();
    // Far more output than a pipe holds, so a write after the reader has gone is certain.
    let images = vec![image.as_os_str(); 2000];
    let mut child = Command::new(env!("CARGO_BIN_EXE_monocatch"))
        .arg("detect")
        .arg("--json")
        .args(&images)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = [0u8; 16];
    child.stdout.take().unwrap().read_exact(&mut first).unwrap();
    // The read end is closed here, as `head` closes it.
    let output = child.wait_with_output().unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(&first[..9], b"{\"image\":");
    assert!(
        output.status.success(),
        "{:?}: {}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        output.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
}
