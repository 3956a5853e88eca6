#!/usr/bin/env bash
# Builds the Debian package `umbra` with cargo-deb ([package.metadata.deb] in daemon/Cargo.toml)
# and checks what it holds: files, modes, conffiles, maintainer scripts. Installs nothing.
#
#   systemd/check-package.sh [--release | --prebuilt]
#
#   --release   (default) `cargo build --release` of umbrad and umbractl, then the package:
#               the .deb to ship, in target/debian/.
#   --prebuilt  package the debug binaries that `cargo test --workspace` already built, with
#               fast compression: checks the packaging in seconds (CI), not a .deb to ship.
#
# Needs cargo-deb $CARGO_DEB_VERSION and dpkg-deb; installs cargo-deb from crates.io
# (`cargo install --locked`, about 1.5 min on 2 cores) when it is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

CARGO_DEB_VERSION=3.8.0
mode=release
for arg in "$@"; do
    case "$arg" in
        --release) mode=release ;;
        --prebuilt) mode=prebuilt ;;
        *) echo "usage: $0 [--release | --prebuilt]" >&2; exit 64 ;;
    esac
done

fail() { echo "check-package: FAIL: $*" >&2; exit 1; }
step() { echo "== $* (${SECONDS}s)"; }

step "cargo-deb $CARGO_DEB_VERSION"
if [ "$(cargo deb --version 2>/dev/null)" != "cargo-deb $CARGO_DEB_VERSION" ]; then
    cargo install cargo-deb --locked --version "$CARGO_DEB_VERSION"
fi
command -v dpkg-deb >/dev/null || fail "dpkg-deb is missing (package dpkg)"

out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT

if [ "$mode" = release ]; then
    step "cargo build --release -p umbrad -p umbractl"
    cargo build --release --locked -p umbrad -p umbractl
    step "cargo deb"
    deb=$(cargo deb -p umbrad --no-build --locked | tail -n 1)
else
    for bin in umbrad umbractl; do
        [ -x "target/debug/$bin" ] || fail "target/debug/$bin is not built: run cargo test --workspace first"
    done
    step "cargo deb (prebuilt debug binaries)"
    # cargo-deb warns that the dev profile is not for releases: that is the point here.
    deb=$(cargo deb -p umbrad --no-build --locked --profile dev --fast -o "$out/" 2>"$out/cargo-deb.err" | tail -n 1) \
        || { cat "$out/cargo-deb.err" >&2; fail "cargo deb failed"; }
    grep -v -e 'dev profile is not supported' -e 'To enable debug symbols' "$out/cargo-deb.err" >&2 || true
fi
[ -f "$deb" ] || fail "cargo deb did not report a .deb (got: $deb)"
echo "$deb"

step "dpkg-deb -c"
dpkg-deb -c "$deb" | tee "$out/contents"
# "-rw-r--r-- 0/0 533 2026-01-01 00:00 ./usr/lib/tmpfiles.d/umbra.conf" -> mode and path
awk '{ print $1, $6 }' "$out/contents" > "$out/modes"

expect() { # MODE PATH
    grep -qx -- "$1 ./$2" "$out/modes" || fail "the package lacks $2 with mode $1"
}
expect -rwxr-xr-x usr/bin/umbrad
expect -rwxr-xr-x usr/bin/umbractl
# Debian 12 has a merged /usr: /lib/systemd/system is /usr/lib/systemd/system.
expect -rw-r--r-- usr/lib/systemd/system/umbrad.service
expect -rw-r--r-- usr/lib/sysusers.d/umbra.conf
expect -rw-r--r-- usr/lib/tmpfiles.d/umbra.conf
expect -rw-r--r-- etc/umbra/umbrad.toml
expect -rw-r--r-- usr/share/doc/umbra/examples/umbrad.toml
expect -rw-r--r-- usr/share/doc/umbra/examples/99-umbra.rules
expect -rw-r--r-- usr/share/doc/umbra/README.md
# Every page of docs/ beside it, so that the README's links resolve in the installed copy too.
for page in docs/*.md; do
    expect -rw-r--r-- "usr/share/doc/umbra/$page"
done
if awk '$1 ~ /^-/ { print $2 }' "$out/modes" | grep -x '\./usr/share/doc/umbra/docs/.*' | grep -vxF -f <(for p in docs/*.md; do echo "./usr/share/doc/umbra/$p"; done); then
    fail "the package holds pages that docs/ does not"
fi
expect -rw-r--r-- usr/share/doc/umbra/copyright
# The udev rules are an example to adapt: never active as installed.
if grep -E '\./(usr/)?lib/udev/|\./etc/udev/' "$out/modes"; then
    fail "udev rules would be active on install"
fi
# Files owned by root; the package creates no user-owned paths (sysusers/tmpfiles do).
if awk '{ print $2 }' "$out/contents" | grep -vx '0/0'; then
    fail "files not owned by root:root"
fi

step "control and maintainer scripts"
dpkg-deb -e "$deb" "$out/control"
grep -qx '/etc/umbra/umbrad.toml' "$out/control/conffiles" || fail "/etc/umbra/umbrad.toml is not a conffile"
grep -q '^Package: umbra$' "$out/control/control" || fail "package name"
grep -q '^Depends:.*systemd' "$out/control/control" || fail "no dependency on systemd"
for script in postinst prerm postrm; do
    [ -x "$out/control/$script" ] || fail "no executable $script"
    sh -n "$out/control/$script" || fail "$script: shell syntax"
done
postinst="$out/control/postinst"
grep -q 'systemd-sysusers .*umbra\.conf' "$postinst" || fail "postinst does not create the user"
grep -q 'systemd-tmpfiles --create umbra\.conf' "$postinst" || fail "postinst does not create /run/umbra"
grep -q 'deb-systemd-helper enable umbrad\.service' "$postinst" || fail "postinst does not enable the unit"
# The user must exist before tmpfiles chowns /run/umbra to it.
[ "$(grep -n 'systemd-sysusers' "$postinst" | cut -d: -f1)" -lt "$(grep -n 'systemd-tmpfiles' "$postinst" | cut -d: -f1)" ] \
    || fail "postinst runs tmpfiles before sysusers"
# Enabled, not started, on first install (the receiver's path must be configured first);
# restarted on upgrade only when running.
if grep -q 'deb-systemd-invoke start' "$postinst"; then fail "postinst starts the unit"; fi
grep -q 'deb-systemd-invoke try-restart umbrad\.service' "$postinst" || fail "postinst does not try-restart on upgrade"
grep -q 'deb-systemd-invoke stop umbrad\.service' "$out/control/prerm" || fail "prerm does not stop the unit on removal"
grep -q 'deb-systemd-helper purge umbrad\.service' "$out/control/postrm" || fail "postrm does not purge the unit's state"

step "packaged files"
dpkg-deb -x "$deb" "$out/root"
cmp systemd/umbrad.service "$out/root/usr/lib/systemd/system/umbrad.service" || fail "packaged unit differs"
cmp systemd/umbra.sysusers "$out/root/usr/lib/sysusers.d/umbra.conf" || fail "packaged sysusers differs"
cmp systemd/umbra.tmpfiles "$out/root/usr/lib/tmpfiles.d/umbra.conf" || fail "packaged tmpfiles differs"
cmp systemd/umbrad.toml "$out/root/etc/umbra/umbrad.toml" || fail "packaged config differs"
cmp config/umbrad.toml "$out/root/usr/share/doc/umbra/examples/umbrad.toml" || fail "packaged reference config differs"
cmp README.md "$out/root/usr/share/doc/umbra/README.md" || fail "packaged README differs"
for page in docs/*.md; do
    cmp "$page" "$out/root/usr/share/doc/umbra/$page" || fail "packaged $page differs"
done
# The packaged daemon accepts the packaged config.
"$out/root/usr/bin/umbrad" --config "$out/root/etc/umbra/umbrad.toml" --check
"$out/root/usr/bin/umbractl" --help >/dev/null

step "ok"
if [ "$mode" = release ]; then
    echo "check-package: ok: $deb"
else
    echo "check-package: ok (a check build of debug binaries, not kept)"
fi
