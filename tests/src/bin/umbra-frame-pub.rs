//! `umbra-frame-pub --config FILE --camera ID [--fps F] IMAGE...`: publishes the images (PGM
//! or PNG) on the `frames` topic of the daemon configured by FILE, as camera ID, in a loop at
//! F frames per second (default 10) until killed. An image given as `off:PATH` goes out as a
//! laser-off frame (`frame_flags::LASER_OFF`). A stand-in camera process for tests and
//! simulators: each frame is written in place into a loaned sample.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use umbra_msg::{frame_flags, frame_format, FrameInfo, FramePublisher};
use umbrad::laser::{read_image, PixelFormat};

fn main() -> anyhow::Result<()> {
    let mut config = None;
    let mut camera = None;
    let mut fps = 10.0f64;
    let mut images = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--config" => config = Some(PathBuf::from(args.next().context("--config FILE")?)),
            "--camera" => camera = Some(args.next().context("--camera ID")?.parse::<u32>()?),
            "--fps" => fps = args.next().context("--fps F")?.parse()?,
            _ => match arg.strip_prefix("off:") {
                Some(path) => images.push((PathBuf::from(path), frame_flags::LASER_OFF)),
                None => images.push((PathBuf::from(arg), 0)),
            },
        }
    }
    let (Some(config), Some(camera_id)) = (config, camera) else {
        bail!("usage: umbra-frame-pub --config FILE --camera ID [--fps F] IMAGE...");
    };
    if images.is_empty() || !(fps > 0.0 && fps <= 1000.0) {
        bail!("give at least one image and an fps in (0, 1000]");
    }
    let config = umbrad::Config::load(&config)?;
    let bus = config.bus.bus_config();
    let frames = images
        .iter()
        .map(|(p, flags)| {
            let image = read_image(p).with_context(|| p.display().to_string())?;
            Ok((image, *flags))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let node = umbra_msg::create_node(&bus, "umbra-frame-pub", true)?;
    let mut publisher = FramePublisher::new(&node, &bus)?;
    let period = Duration::from_secs_f64(1.0 / fps);
    let mut next = Instant::now();
    for (image, flags) in frames.iter().cycle() {
        let format = match image.format {
            PixelFormat::Gray8 => frame_format::GRAY8,
            PixelFormat::Yuyv => frame_format::YUYV,
            PixelFormat::Rgb8 => frame_format::RGB8,
        };
        let info = FrameInfo {
            camera_id,
            mono_ns: umbra_msg::mono_now_ns(),
            width: image.width,
            height: image.height,
            stride: image.width * image.format.bytes_per_pixel() as u32,
            format,
            flags: *flags,
        };
        publisher.publish(&info, &image.data)?;
        next += period;
        if node
            .wait(next.saturating_duration_since(Instant::now()))
            .is_err()
        {
            break;
        }
    }
    Ok(())
}
