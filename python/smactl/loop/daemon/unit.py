"""The systemd unit of this install: `smactl systemd-unit` prints it, and the package's
`data/smactl.service` is it for an install in /usr/local (a test keeps the two the same).

Hardened to a `systemd-analyze security` exposure under 3.0 while what the daemon needs still
works: SocketCAN (`AF_CAN`, `AF_NETLINK` to find the interface), V4L2 cameras and USB serial
drivers (their device classes allowed, every other device closed), the control socket
(`RuntimeDirectory=`), the latched faults (`StateDirectory=`), the logs (`LogsDirectory=`), the
live view on loopback only (`IPAddressAllow=localhost`) and real-time scheduling without a
capability (`LimitRTPRIO=`, `LimitMEMLOCK=`; no `RestrictRealtime=`).
"""

from __future__ import annotations

import shlex
import shutil
import sys
from pathlib import Path

#: Where the unit reads the config unless told otherwise.
DEFAULT_CONFIG = Path("/etc/smactl/smactl.toml")

_UNIT = """\
# smactl: real-time strain control of SMA wire actuators, as a systemd service.
# Written by `smactl systemd-unit` for this install; print it again after moving the install.
#
# Install (as root):
#   useradd --system --no-create-home --user-group {user}    # operators: usermod -aG {user} NAME
#   smactl systemd-unit --config {config} > /etc/systemd/system/smactl.service
#   install -D -m 0640 -g {user} smactl.toml {config}
#   systemctl daemon-reload && systemctl enable --now smactl
#
# The daemon sends READY=1 once its loop runs, WATCHDOG=1 only while the loop is healthy (so a
# stalled loop is killed and restarted; a restarted daemon starts with every wire at zero
# current and its latched faults still held), STATUS= lines (`systemctl status smactl`),
# STOPPING=1 on SIGTERM (current to zero within one period, logs closed with their index) and
# RELOADING=1 on SIGHUP (a bad config file keeps the old one). The journal gets one line per
# accepted command and per fault. The control socket is /run/smactl/smactl.sock (mode 0660:
# members of group {user} can use the CLI), the latched faults /var/lib/smactl, the MCAP logs
# /var/log/smactl.

[Unit]
Description=smactl SMA actuator controller
After=network.target
# For a CAN adapter, also wait for it, e.g.:
# After=sys-subsystem-net-devices-can0.device
# BindsTo=sys-subsystem-net-devices-can0.device

[Service]
Type=notify
NotifyAccess=main
ExecStart={exec_start} run --config {config}
ExecReload=/bin/kill -HUP $MAINPID
KillSignal=SIGTERM
TimeoutStartSec=30
TimeoutStopSec=5
WatchdogSec=2
Restart=on-failure
RestartSec=2
User={user}
Group={user}
# A camera or a serial driver owned by another group: add it, e.g. SupplementaryGroups=video
UMask=0027
RuntimeDirectory=smactl
RuntimeDirectoryMode=0750
StateDirectory=smactl
StateDirectoryMode=0750
LogsDirectory=smactl
LogsDirectoryMode=0750
# Real time without a capability: SCHED_FIFO up to priority 90 and locked memory allowed.
LimitRTPRIO=90
LimitMEMLOCK=infinity
Nice=-5
# Hardening (`systemd-analyze security smactl`: under 3.0).
NoNewPrivileges=yes
CapabilityBoundingSet=
AmbientCapabilities=
ProtectSystem=strict
ProtectHome=yes
PrivateTmp=yes
PrivateMounts=yes
ProtectKernelTunables=yes
ProtectKernelModules=yes
ProtectKernelLogs=yes
ProtectControlGroups=yes
ProtectClock=yes
ProtectHostname=yes
ProtectProc=invisible
ProcSubset=pid
LockPersonality=yes
RestrictNamespaces=yes
RestrictSUIDSGID=yes
RemoveIPC=yes
SystemCallArchitectures=native
SystemCallFilter=@system-service
SystemCallFilter=~@privileged @mount @debug @cpu-emulation @obsolete @raw-io @reboot @swap
SystemCallErrorNumber=EPERM
# Devices: V4L2 cameras and USB serial drivers; CAN is a network interface, not a device.
DevicePolicy=closed
DeviceAllow=char-video4linux rw
DeviceAllow=char-ttyUSB rw
DeviceAllow=char-ttyACM rw
# The live view listens on loopback only; another address needs it here too (and has no
# authentication: see docs/daemon.md).
IPAddressDeny=any
IPAddressAllow=localhost
RestrictAddressFamilies=AF_UNIX AF_CAN AF_NETLINK AF_INET AF_INET6

[Install]
WantedBy=multi-user.target
"""


def exec_start(python: str | None = None) -> str:
    """The command that starts this install's `smactl`: the console script beside the
    interpreter (a virtual environment's `bin/smactl`), else `PYTHON -m smactl.cli`; always an
    absolute path, which systemd requires."""
    interpreter = Path(python or sys.executable).absolute()
    script = interpreter.parent / "smactl"
    if script.is_file():
        return shlex.quote(str(script))
    found = shutil.which("smactl")
    if found is not None and Path(found).resolve().parent == interpreter.resolve().parent:
        return shlex.quote(str(Path(found).absolute()))
    return f"{shlex.quote(str(interpreter))} -m smactl.cli"


def render(
    config: Path = DEFAULT_CONFIG, *, command: str | None = None, user: str = "smactl"
) -> str:
    """The unit text: `command` (default `exec_start()`) run with `config` as user `user`."""
    if not config.is_absolute():
        raise ValueError(f"the config path must be absolute (systemd runs elsewhere): {config}")
    return _UNIT.format(
        exec_start=command or exec_start(),
        config=shlex.quote(str(config)),
        user=user,
    )
