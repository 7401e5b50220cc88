"""Discovery on one machine past 32 participants: the shipped Fast DDS profile (ROS-free).

With ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` rmw_fastrtps (Jazzy) adds its own UDPv4
transport that probes participant slots 0-31 only and announces every interface of the host;
past 32 processes on one host participants silently miss each other. The project ships
``config/fastdds_localhost.xml`` (UDPv4 bound to 127.0.0.1 probing 120 participant slots,
the most one domain's ports hold; unicast discovery to 127.0.0.1) and runs it as
``SYSTEM_DEFAULT`` discovery, so rmw leaves the profile's transports alone.

:func:`discovery_env` is the one home of that choice. It maps an environment to the
variables to set (or, with ``None``, unset):

* ``LOCALHOST`` without a user profile and without ``ROS_STATIC_PEERS``: the shipped profile,
  ``SYSTEM_DEFAULT``, and the marker ``VESSEL_FORMATION_DDS_PROFILE`` (so a later change of
  mind by the user -- ``SUBNET``, static peers -- is recognised and undone);
* a profile the user named (``FASTRTPS_DEFAULT_PROFILES_FILE`` or
  ``FASTDDS_DEFAULT_PROFILES_FILE``): kept as it is, after checking that it is a readable,
  well-formed Fast DDS XML file (:class:`ConfigError` naming it otherwise);
* anything else (multi-host: ``SUBNET``, static peers): nothing of ours.

``python -m vessel_formation.dds_profile`` prints the result as shell ``export``/``unset``
lines (``scripts/env.sh``, ``scripts/lib/nodes.sh``); exit status 2 and a message naming the
file for a bad user profile.
"""
from __future__ import annotations

import os
import shlex
import sys
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path

from vessel_formation.errors import ConfigError

PROFILE_NAME = 'fastdds_localhost.xml'
PROFILE_VARS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
RANGE_VAR = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
#: set (to the profile's path) when the shipped profile was applied by this module
MARKER_VAR = 'VESSEL_FORMATION_DDS_PROFILE'
#: root elements Fast DDS 2.x accepts in a profiles file
XML_ROOTS = ('dds', 'profiles')


def shipped_profile() -> Path:
    """The installed ``share/vessel_formation/config/fastdds_localhost.xml``, else the
    checkout's ``config/`` (running from source)."""
    here = Path(__file__).resolve()
    candidates = [here.parents[1] / 'config' / PROFILE_NAME]
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            candidates.insert(0, Path(get_package_share_directory('vessel_formation'))
                              / 'config' / PROFILE_NAME)
        except PackageNotFoundError:
            pass
    except ImportError:
        pass
    for path in candidates:
        if path.is_file():
            return path
    raise ConfigError(PROFILE_NAME, 'the shipped Fast DDS profile is missing (tried '
                      + ', '.join(map(str, candidates)) + '); rebuild: scripts/setup.sh')


def check_profile(path: str, variable: str) -> None:
    """Raise :class:`ConfigError` unless ``path`` is a readable, well-formed Fast DDS XML
    profiles file (root ``<dds>`` or ``<profiles>``)."""
    where = f'{variable}={path}'
    try:
        text = Path(path).read_bytes()
    except OSError as err:
        raise ConfigError(where, f'the Fast DDS profile cannot be read ({err.strerror})'
                          ) from None
    try:
        root = ET.fromstring(text)
    except ET.ParseError as err:
        raise ConfigError(where, f'the Fast DDS profile is not well-formed XML ({err})'
                          ) from None
    tag = root.tag.rsplit('}', 1)[-1]
    if tag not in XML_ROOTS:
        raise ConfigError(where, 'the Fast DDS profile must have a root element <dds> or '
                          '<profiles>', value=f'<{tag}>')


def discovery_env(environ: Mapping[str, str]) -> dict[str, str | None]:
    """The variables to change for this environment's discovery (None: unset them)."""
    marker = environ.get(MARKER_VAR)
    user = [(v, environ[v]) for v in PROFILE_VARS
            if environ.get(v) and environ.get(v) != marker]
    if user:
        for variable, path in user:
            check_profile(path, variable)
        return {}
    rng = environ.get(RANGE_VAR, '')
    ours_active = bool(marker) and rng == 'SYSTEM_DEFAULT'
    wants_local = (rng == 'LOCALHOST' or ours_active) and not environ.get('ROS_STATIC_PEERS')
    if wants_local:
        path = str(shipped_profile())
        return {'FASTRTPS_DEFAULT_PROFILES_FILE': path, 'FASTDDS_DEFAULT_PROFILES_FILE': None,
                RANGE_VAR: 'SYSTEM_DEFAULT', MARKER_VAR: path}
    if marker:                                 # ours, but the user widened discovery since
        return {'FASTRTPS_DEFAULT_PROFILES_FILE': None, 'FASTDDS_DEFAULT_PROFILES_FILE': None,
                RANGE_VAR: 'LOCALHOST' if rng == 'SYSTEM_DEFAULT' else rng, MARKER_VAR: None}
    return {}


def apply(environ: dict[str, str] | None = None) -> None:
    """Apply :func:`discovery_env` to ``environ`` (default: this process, before rclpy.init)."""
    env = os.environ if environ is None else environ
    for key, value in discovery_env(env).items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value


def uses_shipped_profile(environ: Mapping[str, str]) -> bool:
    """True if nodes started in ``environ`` run on the shipped loopback profile."""
    after = dict(environ)
    apply(after)
    return bool(after.get(MARKER_VAR))


def main(argv: list[str] | None = None) -> int:
    """Print ``export``/``unset`` lines for the current environment; 2 on a bad profile."""
    del argv
    try:
        changes = discovery_env(os.environ)
    except ConfigError as err:
        print(f'error: {err}', file=sys.stderr)
        return 2
    for key, value in changes.items():
        print(f'unset {key}' if value is None else f'export {key}={shlex.quote(value)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
