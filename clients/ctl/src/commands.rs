//! `umbractl status` and `umbractl devices`: subscribe, take each topic's current sample, print
//! it, exit. Also the one function that writes to stdout ([`emit`]).

use std::io::{self, Write};
use std::time::Instant;

use umbra_msg::{topic, BusError, Client, DeviceStatus};

use crate::failure::Failure;
use crate::render::{render_device_lines_json, render_devices_table, Format};
use crate::topics::{first_sample, subscribe, Feed, FIRST_SAMPLE_WAIT};

/// Prints the current sample of every topic in [`topic::ALL`] that a daemon publishes.
/// [`Failure::NoDaemon`] when no topic exists or none has a publisher; a topic that has one but
/// gives no sample within [`FIRST_SAMPLE_WAIT`] is reported on stderr.
pub fn status(client: &Client, format: Format, out: &mut dyn Write) -> Result<(), Failure> {
    let mut feeds = Vec::new();
    for &name in topic::ALL {
        match subscribe_known(client, name)? {
            Some(feed) if feed.publishers() > 0 => feeds.push(feed),
            // A topic held open by some client after the daemon stopped has no publisher and
            // no current sample to give.
            Some(_) | None => {}
        }
    }
    if feeds.is_empty() {
        return Err(Failure::no_daemon(client.bus()));
    }
    // One deadline for all topics: they fill up concurrently.
    let deadline = Instant::now() + FIRST_SAMPLE_WAIT;
    let mut samples = Vec::new();
    for feed in &feeds {
        samples.push((feed.topic(), feed.first_sample(client, deadline)?));
    }
    if samples.iter().all(|(_, s)| s.is_none()) {
        return Err(silent_daemon(client));
    }
    let now = umbra_msg::mono_now_ns();
    for (name, sample) in samples {
        match sample {
            Some(sample) => emit(out, &sample.render(format, now))?,
            None => eprintln!(
                "umbractl: topic {name:?} has a publisher but sent no sample within {} s",
                FIRST_SAMPLE_WAIT.as_secs_f32()
            ),
        }
    }
    Ok(())
}

/// Prints the current device status: a table, or (JSON) one object per device.
pub fn devices(client: &Client, format: Format, out: &mut dyn Write) -> Result<(), Failure> {
    let subscription = match client.subscribe::<DeviceStatus>() {
        Ok(s) if s.publishers() > 0 => s,
        Ok(_) | Err(BusError::NoDaemon { .. }) => return Err(Failure::no_daemon(client.bus())),
        Err(e) => return Err(e.into()),
    };
    let status = first_sample(client, &subscription, Instant::now() + FIRST_SAMPLE_WAIT)?
        .ok_or_else(|| silent_daemon(client))?;
    match format {
        Format::Human => emit(out, render_devices_table(&status).trim_end()),
        Format::Json => {
            for line in render_device_lines_json(&status) {
                emit(out, &line)?;
            }
            Ok(())
        }
    }
}

/// Subscribes to a topic that [`topic::ALL`] lists; `None` when no daemon created it.
pub(crate) fn subscribe_known(
    client: &Client,
    name: &'static str,
) -> Result<Option<Box<dyn Feed>>, Failure> {
    match subscribe(client, name) {
        Some(Ok(feed)) => Ok(Some(feed)),
        Some(Err(BusError::NoDaemon { .. })) => Ok(None),
        Some(Err(e)) => Err(e.into()),
        None => Err(unknown_topic(name)),
    }
}

/// A topic of `umbra_msg` that this build of umbractl has no payload type for.
pub(crate) fn unknown_topic(name: &str) -> Failure {
    Failure::Other(anyhow::anyhow!(
        "this umbractl does not know how to read topic {name:?}"
    ))
}

/// Publishers are registered but nothing arrives: most likely a daemon that died without
/// removing its ports.
fn silent_daemon(client: &Client) -> Failure {
    let bus = client.bus();
    Failure::NoDaemon(format!(
        "no umbrad running in bus domain {:?} (root {}): its topics have publishers but no \
         sample arrived within {} s (a daemon that crashed?)",
        bus.domain,
        bus.root.display(),
        FIRST_SAMPLE_WAIT.as_secs_f32()
    ))
}

/// Writes `text` and a newline to `out` and flushes: the reader is often another program on a
/// pipe. A reader that went away is [`Failure::StdoutClosed`].
pub fn emit(out: &mut dyn Write, text: &str) -> Result<(), Failure> {
    writeln!(out, "{text}")
        .and_then(|()| out.flush())
        .map_err(|e| match e.kind() {
            io::ErrorKind::BrokenPipe => Failure::StdoutClosed,
            _ => Failure::Other(anyhow::Error::new(e).context("cannot write to stdout")),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    struct ClosedPipe;

    impl Write for ClosedPipe {
        fn write(&mut self, _: &[u8]) -> io::Result<usize> {
            Err(io::ErrorKind::BrokenPipe.into())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn emit_writes_a_line_and_treats_a_closed_pipe_as_the_end() {
        let mut out = Vec::new();
        emit(&mut out, "a").unwrap();
        emit(&mut out, "b").unwrap();
        assert_eq!(out, b"a\nb\n");
        assert!(matches!(
            emit(&mut ClosedPipe, "x"),
            Err(Failure::StdoutClosed)
        ));
    }
}
