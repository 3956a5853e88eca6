//! `umbractl status` and `umbractl devices`: subscribe, take each topic's current sample, print
//! it, exit. Also the one function that writes to stdout ([`emit`]).

use std::io::{self, Write};
use std::time::Instant;

use umbra_msg::{topic, BusConfig, BusError, Client, DeviceStatus};

use crate::failure::Failure;
use crate::render::{render_devices_table, Format};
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
            for line in umbra_msg::json::device_lines(&status) {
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

/// Publishers are registered but nothing arrives: a daemon of another user that cannot open
/// what this client created (iceoryx2 0.10 makes every bus file private to its creator), or a
/// daemon that died without removing its ports.
fn silent_daemon(client: &Client) -> Failure {
    let bus = client.bus();
    if let Some(failure) = foreign_bus(bus) {
        return failure;
    }
    Failure::NoDaemon(format!(
        "no umbrad running in bus domain {:?} (root {}): its topics have publishers but no \
         sample arrived within {} s (a daemon that crashed?)",
        bus.domain,
        bus.root.display(),
        FIRST_SAMPLE_WAIT.as_secs_f32()
    ))
}

/// [`Failure::Permission`] when the bus belongs to another user, whose daemon cannot open what
/// a client of this user creates (iceoryx2 0.10 makes every bus file private to its creator).
pub(crate) fn foreign_bus(bus: &BusConfig) -> Option<Failure> {
    let owner = foreign_owner(&bus.root)?;
    Some(Failure::Permission(format!(
        "the bus in domain {:?} (root {}) belongs to user {owner}, and its daemon cannot \
         open what a client of another user creates: run this client as that user \
         (e.g. `sudo -u {owner} umbractl ...`)",
        bus.domain,
        bus.root.display()
    )))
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

/// The name (or uid) of the owner of `dir` when that is not this process's effective user.
fn foreign_owner(dir: &std::path::Path) -> Option<String> {
    use std::os::unix::fs::MetadataExt;
    let uid = std::fs::metadata(dir).ok()?.uid();
    // SAFETY: geteuid has no preconditions.
    if uid == unsafe { libc::geteuid() } {
        return None;
    }
    Some(user_name(uid).unwrap_or_else(|| format!("uid {uid}")))
}

/// Looks a user name up in the password database.
fn user_name(uid: u32) -> Option<String> {
    // SAFETY: passwd is plain data (integers and pointers); all-zero is a valid value.
    let mut pwd: libc::passwd = unsafe { std::mem::zeroed() };
    let mut buf = vec![0 as libc::c_char; 4096];
    let mut result: *mut libc::passwd = std::ptr::null_mut();
    // SAFETY: getpwuid_r writes into `pwd` and `buf`, both ours and sized as passed; `result`
    // is null or points at `pwd`.
    let rc = unsafe { libc::getpwuid_r(uid, &mut pwd, buf.as_mut_ptr(), buf.len(), &mut result) };
    if rc != 0 || result.is_null() || pwd.pw_name.is_null() {
        return None;
    }
    // SAFETY: pw_name points into `buf`, NUL-terminated by getpwuid_r.
    let name = unsafe { std::ffi::CStr::from_ptr(pwd.pw_name) };
    Some(name.to_string_lossy().into_owned())
}

#[cfg(test)]
mod owner_tests {
    use super::*;

    #[test]
    fn a_directory_of_our_own_has_no_foreign_owner() {
        let own = std::env::temp_dir().join(format!("umbractl-owner-{}", std::process::id()));
        std::fs::create_dir_all(&own).unwrap();
        assert_eq!(foreign_owner(&own), None);
        std::fs::remove_dir_all(&own).unwrap();
        assert_eq!(
            foreign_owner(std::path::Path::new("/nonexistent/umbra")),
            None
        );
    }

    #[test]
    fn root_has_a_name() {
        assert_eq!(user_name(0).as_deref(), Some("root"));
    }
}
