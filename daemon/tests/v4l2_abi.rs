//! `v4l2::raw` agrees with the system's `<linux/videodev2.h>`: a C program compiled against the
//! header prints the size, alignment, field offsets and field sizes of every structure
//! `v4l2::raw` declares, every constant and every ioctl number, and each is compared with the
//! value the Rust declarations give.
//!
//! Each check is a C expression and the Rust value it must equal; the C program prints
//! `expression value` per line. Without a C compiler (`cc`) or without the header (Debian's
//! `linux-libc-dev`) the test says so and passes.

use std::mem::{align_of, offset_of, size_of};
use std::path::PathBuf;
use std::process::Command;

use umbrad::v4l2::raw;

/// Size of the field a projection points at (the projection is never called).
fn field_size<T, F>(_project: fn(&T) -> &F) -> usize {
    size_of::<F>()
}

/// Alignment of the field a projection points at (the projection is never called).
fn field_align<T, F>(_project: fn(&T) -> &F) -> usize {
    align_of::<F>()
}

fn u64_of(value: usize) -> u64 {
    u64::try_from(value).unwrap()
}

/// C expressions and the values the Rust side gives them.
#[derive(Default)]
struct Checks(Vec<(String, u64)>);

impl Checks {
    fn push(&mut self, c_expr: String, rust: u64) {
        assert!(
            !self.0.iter().any(|(e, _)| *e == c_expr),
            "duplicate check {c_expr}"
        );
        self.0.push((c_expr, rust));
    }
}

/// Size and alignment of `struct $c` against `$r`, then offset, size and alignment of each field
/// (C name => Rust name). Fields inside unions go through `union_members!`.
macro_rules! layout {
    ($checks:ident, $c:ident => $r:ty { $($cf:ident => $rf:ident),+ $(,)? }) => {{
        let c = concat!("struct ", stringify!($c));
        $checks.push(format!("sizeof({c})"), u64_of(size_of::<$r>()));
        $checks.push(format!("_Alignof({c})"), u64_of(align_of::<$r>()));
        $(
            let cf = stringify!($cf);
            $checks.push(format!("offsetof({c}, {cf})"), u64_of(offset_of!($r, $rf)));
            $checks.push(
                format!("sizeof((({c} *)0)->{cf})"),
                u64_of(field_size(|s: &$r| &s.$rf)),
            );
            $checks.push(
                format!("__alignof__((({c} *)0)->{cf})"),
                u64_of(field_align(|s: &$r| &s.$rf)),
            );
        )+
    }};
}

/// Offset (from the start of `struct $c`), size and alignment of the members of the union
/// field `$cu` (Rust `$ru`).
macro_rules! union_members {
    ($checks:ident, $c:ident => $r:ty, $cu:ident => $ru:ident { $($cf:ident => $rf:ident),+ $(,)? }) => {{
        let c = concat!("struct ", stringify!($c));
        let cu = stringify!($cu);
        $(
            let cf = stringify!($cf);
            $checks.push(
                format!("offsetof({c}, {cu}.{cf})"),
                u64_of(offset_of!($r, $ru.$rf)),
            );
            $checks.push(
                format!("sizeof((({c} *)0)->{cu}.{cf})"),
                // SAFETY: the projection only names the field; it is never called.
                u64_of(field_size(|s: &$r| unsafe { &s.$ru.$rf })),
            );
            $checks.push(
                format!("__alignof__((({c} *)0)->{cu}.{cf})"),
                // SAFETY: as above.
                u64_of(field_align(|s: &$r| unsafe { &s.$ru.$rf })),
            );
        )+
    }};
}

/// `V4L2_$name` against `raw::$name`.
macro_rules! constants {
    ($checks:ident, $($name:ident),+ $(,)?) => {
        $(
            $checks.push(concat!("V4L2_", stringify!($name)).to_string(), u64::from(raw::$name));
        )+
    };
}

/// `$name` against `raw::$name`. Compared as 32-bit values: the C macros are `unsigned int`
/// expressions and `libc::Ioctl` is `c_int` on some C libraries.
macro_rules! ioctls {
    ($checks:ident, $($name:ident),+ $(,)?) => {
        $(
            $checks.push(
                format!("(unsigned int)({})", stringify!($name)),
                u64::from(raw::$name as u32),
            );
        )+
    };
}

fn checks() -> Checks {
    let mut checks = Checks::default();
    let k = &mut checks;

    layout!(k, v4l2_capability => raw::Capability {
        driver => driver,
        card => card,
        bus_info => bus_info,
        version => version,
        capabilities => capabilities,
        device_caps => device_caps,
        reserved => reserved,
    });
    layout!(k, v4l2_fmtdesc => raw::FmtDesc {
        index => index,
        type => type_,
        flags => flags,
        description => description,
        pixelformat => pixelformat,
        mbus_code => mbus_code,
        reserved => reserved,
    });
    layout!(k, v4l2_pix_format => raw::PixFormat {
        width => width,
        height => height,
        pixelformat => pixelformat,
        field => field,
        bytesperline => bytesperline,
        sizeimage => sizeimage,
        colorspace => colorspace,
        priv => priv_,
        flags => flags,
        ycbcr_enc => ycbcr_enc,
        hsv_enc => ycbcr_enc,
        quantization => quantization,
        xfer_func => xfer_func,
    });
    layout!(k, v4l2_format => raw::Format {
        type => type_,
        fmt => fmt,
    });
    union_members!(k, v4l2_format => raw::Format, fmt => fmt {
        pix => pix,
        raw_data => raw_data,
    });
    layout!(k, v4l2_requestbuffers => raw::RequestBuffers {
        count => count,
        type => type_,
        memory => memory,
        capabilities => capabilities,
        flags => flags,
        reserved => reserved,
    });
    layout!(k, v4l2_timecode => raw::TimeCode {
        type => type_,
        flags => flags,
        frames => frames,
        seconds => seconds,
        minutes => minutes,
        hours => hours,
        userbits => userbits,
    });
    layout!(k, v4l2_buffer => raw::Buffer {
        index => index,
        type => type_,
        bytesused => bytesused,
        flags => flags,
        field => field,
        timestamp => timestamp,
        timecode => timecode,
        sequence => sequence,
        memory => memory,
        m => m,
        length => length,
        reserved2 => reserved2,
        request_fd => request_fd,
        reserved => request_fd,
    });
    union_members!(k, v4l2_buffer => raw::Buffer, m => m {
        offset => offset,
        userptr => userptr,
        planes => planes,
        fd => fd,
    });
    layout!(k, v4l2_fract => raw::Fract {
        numerator => numerator,
        denominator => denominator,
    });
    layout!(k, v4l2_captureparm => raw::CaptureParm {
        capability => capability,
        capturemode => capturemode,
        timeperframe => timeperframe,
        extendedmode => extendedmode,
        readbuffers => readbuffers,
        reserved => reserved,
    });
    layout!(k, v4l2_streamparm => raw::StreamParm {
        type => type_,
        parm => parm,
    });
    union_members!(k, v4l2_streamparm => raw::StreamParm, parm => parm {
        capture => capture,
        raw_data => raw_data,
    });

    constants!(
        k,
        BUF_TYPE_VIDEO_CAPTURE,
        MEMORY_MMAP,
        FIELD_ANY,
        FIELD_NONE,
        CAP_VIDEO_CAPTURE,
        CAP_READWRITE,
        CAP_STREAMING,
        CAP_DEVICE_CAPS,
        BUF_FLAG_MAPPED,
        BUF_FLAG_QUEUED,
        BUF_FLAG_DONE,
        BUF_FLAG_ERROR,
        BUF_FLAG_TIMESTAMP_MASK,
        BUF_FLAG_TIMESTAMP_UNKNOWN,
        BUF_FLAG_TIMESTAMP_MONOTONIC,
        BUF_FLAG_TIMESTAMP_COPY,
        BUF_FLAG_TSTAMP_SRC_MASK,
        BUF_FLAG_TSTAMP_SRC_EOF,
        BUF_FLAG_TSTAMP_SRC_SOE,
        CAP_TIMEPERFRAME,
        FMT_FLAG_COMPRESSED,
        PIX_FMT_GREY,
        PIX_FMT_YUYV,
        PIX_FMT_MJPEG,
        PIX_FMT_JPEG,
    );
    k.push(
        "v4l2_fourcc('A', 'B', 'C', 'D')".to_string(),
        u64::from(raw::fourcc(b'A', b'B', b'C', b'D')),
    );

    ioctls!(
        k,
        VIDIOC_QUERYCAP,
        VIDIOC_ENUM_FMT,
        VIDIOC_G_FMT,
        VIDIOC_S_FMT,
        VIDIOC_REQBUFS,
        VIDIOC_QUERYBUF,
        VIDIOC_QBUF,
        VIDIOC_DQBUF,
        VIDIOC_STREAMON,
        VIDIOC_STREAMOFF,
        VIDIOC_G_PARM,
        VIDIOC_S_PARM,
    );

    checks
}

/// The C program: one `printf` per check, `expression value`.
fn c_program(checks: &Checks) -> String {
    let mut src = String::from(
        "#include <stddef.h>\n\
         #include <stdio.h>\n\
         #include <linux/videodev2.h>\n\
         \n\
         int main(void) {\n",
    );
    for (expr, _) in &checks.0 {
        assert!(!expr.contains(['"', '\\', '%']), "{expr}");
        src.push_str(&format!(
            "    printf(\"%s %llu\\n\", \"{expr}\", (unsigned long long)({expr}));\n"
        ));
    }
    src.push_str("    return 0;\n}\n");
    src
}

/// A directory of our own under the system's temporary directory, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new() -> TempDir {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos();
        let path =
            std::env::temp_dir().join(format!("umbrad-v4l2-abi-{}-{nanos}", std::process::id()));
        std::fs::create_dir(&path).unwrap();
        TempDir(path)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn layouts_constants_and_ioctl_numbers_match_the_system_header() {
    let checks = checks();
    let dir = TempDir::new();
    let source = dir.0.join("v4l2_abi.c");
    let binary = dir.0.join("v4l2_abi");
    std::fs::write(&source, c_program(&checks)).unwrap();

    let compiled = match Command::new("cc")
        .arg("-std=gnu11")
        .arg("-o")
        .arg(&binary)
        .arg(&source)
        .output()
    {
        Ok(output) => output,
        Err(e) => {
            println!("note: cannot run `cc` ({e}); skipping");
            return;
        }
    };
    if !compiled.status.success() {
        let stderr = String::from_utf8_lossy(&compiled.stderr);
        // gcc: "No such file or directory"; clang: "file not found".
        let missing = stderr.contains("No such file") || stderr.contains("not found");
        if stderr.contains("videodev2.h") && missing {
            println!("note: <linux/videodev2.h> not found (install linux-libc-dev); skipping");
            return;
        }
        panic!("cc failed ({}):\n{stderr}", compiled.status);
    }

    let run = Command::new(&binary).output().unwrap();
    assert!(run.status.success(), "the C program failed: {}", run.status);
    let stdout = String::from_utf8(run.stdout).unwrap();
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(
        lines.len(),
        checks.0.len(),
        "the C program printed {} lines for {} checks",
        lines.len(),
        checks.0.len()
    );

    let mut mismatches = Vec::new();
    for ((expr, rust), line) in checks.0.iter().zip(&lines) {
        let Some((name, value)) = line.rsplit_once(' ') else {
            mismatches.push(format!("{expr}: unreadable line {line:?}"));
            continue;
        };
        if name != expr {
            mismatches.push(format!("{expr}: the C program printed {line:?}"));
            continue;
        }
        match value.parse::<u64>() {
            Ok(c) if c == *rust => {}
            Ok(c) => mismatches.push(format!("{expr}: C {c} ({c:#x}), Rust {rust} ({rust:#x})")),
            Err(e) => mismatches.push(format!("{expr}: unreadable value {value:?}: {e}")),
        }
    }
    assert!(
        mismatches.is_empty(),
        "{} of {} values differ from <linux/videodev2.h>:\n{}",
        mismatches.len(),
        checks.0.len(),
        mismatches.join("\n")
    );
    println!("{} values agree with <linux/videodev2.h>", checks.0.len());
}
