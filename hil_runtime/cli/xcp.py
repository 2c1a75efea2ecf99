"""`hil a2l`: the ASAM A2L file of the runtime's XCP-on-CAN slave for one controller; `hil cal`: a small
XCP master (pyXCP) that lists, reads, writes and watches the runtime's values by name; it unlocks
CAL/PAG with pyXCP's own seed-and-key hook (``seed_n_key_function``) and the key of $HIL_XCP_KEY_FILE."""
from __future__ import annotations

import logging
import struct
import time
from pathlib import Path

from ..canio.bus import add_bus_arguments, bus_call
from ..config.vehicle import load_vehicle
from ..control.registry import CONTROLLER_NAMES
from ..interface import vehicle_interface
from ..paths import resolve_config, runs_root
from ..runtime.calibration import calibration_groups
from ..xcp import XcpConfig
from ..xcp.a2l import a2l_text
from ..xcp.image import calibration_entries, measurement_entries
from ..xcp.protection import KEY_FILE_ENV, hmac_key, key_from_environment


def write_a2l(controller: str, path: str | Path, xcp: XcpConfig = XcpConfig()) -> tuple[Path, int, int]:
    """Write the A2L of ``controller``'s memory image to ``path``; (path, CHARACTERISTICs, MEASUREMENTs)."""
    cal, meas = calibration_entries(calibration_groups(controller)), measurement_entries()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(a2l_text(controller, cal, meas, xcp), encoding="ascii")
    return path, len(cal), len(meas)


def xcp_ids(args) -> XcpConfig:
    """The XCP CAN IDs of the interface map the arguments name (default: the project's map)."""
    vehicle = load_vehicle(resolve_config("tell_ev", "vehicles"))     # IDs do not depend on the vehicle
    return vehicle_interface(args.map, args.dbc_file, vehicle).xcp


def _map_args(p) -> None:
    p.add_argument("--map", default=None, metavar="MAP", help="interface map whose xcp: section has the CAN IDs")
    p.add_argument("--dbc", dest="dbc_file", default=None, metavar="FILE", help="the map's DBC (default: its own)")


def cmd_a2l(args) -> int:
    xcp = xcp_ids(args)
    path, n_cal, n_meas = write_a2l(args.controller, args.out or runs_root() / f"{args.controller}.a2l", xcp)
    print(path)
    print(f"{n_cal} CHARACTERISTICs, {n_meas} MEASUREMENTs, CAN 0x{xcp.request_id:X}/0x{xcp.response_id:X}")
    return 0


def _entries(controller: str) -> dict:
    return {e.name: e for e in [*calibration_entries(calibration_groups(controller)), *measurement_entries()]}


def _unit(e) -> str:
    return getattr(e, "unit", None) or e.tunable.unit


def _decode(e, raw: bytes) -> float:
    return struct.unpack("<d" if e.size == 8 else "<f", raw)[0]


def _read(m, e) -> float:
    """The value of entry ``e`` from the slave (one SHORT_UPLOAD, or SET_MTA + UPLOADs for 8 bytes)."""
    if e.size <= 7:
        return _decode(e, bytes(m.shortUpload(e.size, e.address)))
    m.setMta(e.address)
    return _decode(e, bytes(m.fetch(e.size)))


def _master(args, xcp: XcpConfig):
    """A pyXCP master on the bus the arguments name (python-can's -i/-c/-b), connected."""
    from pyxcp.config import create_application_from_config   # deferred: pyxcp
    from pyxcp.master import Master
    space, base = bus_call(None, args)
    can_cfg = {**base, **vars(space)}
    can_cfg.pop("bus_kwargs", None)
    transport = {"interface": can_cfg.get("interface") or "socketcan",
                 "channel": str(can_cfg.get("channel") or "vcan0"),
                 "can_id_master": xcp.request_id, "can_id_slave": xcp.response_id}
    if can_cfg.get("bitrate"):
        transport["bitrate"] = int(can_cfg["bitrate"])
    general = {"disable_error_handling": True}
    secret = key_from_environment()
    if secret is not None:
        general["seed_n_key_function"] = hmac_key(secret)     # pyXCP's hook: (resource, seed) -> key
    app = create_application_from_config({"Transport": {"CAN": transport}, "General": general},
                                         log_level=logging.ERROR)
    m = Master("can", config=app)
    m.__enter__()
    m.connect()
    m.getCommModeInfo()
    return m


def cmd_cal(args) -> int:
    from pyxcp.types import XcpResponseError, XcpTimeoutError   # deferred: pyxcp
    entries = _entries(args.controller)
    names = args.names if args.action != "list" else []
    unknown = [n for n in (names[:1] if args.action == "set" else names) if n not in entries]
    if unknown:
        print(f"hil cal: {unknown[0]}: not a value of {args.controller} "
              f"(`hil cal --controller {args.controller} list`)")
        return 2
    if args.action == "list":
        print(f"{'name':<28} {'kind':<12} {'unit':<7} {'address':<10} range / meaning")
        for e in entries.values():
            kind = "calibration" if e.size == 8 else "measurement"
            rng = f"[{e.tunable.minimum:g}, {e.tunable.maximum:g}] {e.tunable.doc}" if e.size == 8 else e.doc
            print(f"{e.name:<28} {kind:<12} {_unit(e):<7} 0x{e.address:08X} {rng}")
        return 0
    xcp = xcp_ids(args)
    try:
        m = _master(args, xcp)
    except XcpTimeoutError as exc:
        print(f"hil cal: no XCP slave answers on 0x{xcp.request_id:X}/0x{xcp.response_id:X} "
              f"(is `hil run --xcp` running on this bus?): {str(exc).splitlines()[0]}")
        return 1
    try:
        if args.action == "get":
            for n in names:
                e = entries[n]
                print(f"{n} = {_read(m, e):g} {_unit(e)}")
        elif args.action == "set":
            if len(names) != 2:
                print("hil cal set: expected NAME VALUE")
                return 2
            e = entries[names[0]]
            if e.size != 8:
                print(f"hil cal: {e.name} is a measurement (read-only)")
                return 2
            if not _unlocked(m, "calpag"):
                print(f"hil cal: the slave's calibration is locked (seed & key) and no key is set: "
                      f"${KEY_FILE_ENV} names the runtime's key file")
                return 1
            try:
                m.push(e.address, 0, struct.pack("<d", float(names[1])))
            except XcpResponseError as exc:
                t = e.tunable
                print(f"hil cal: {e.name} = {names[1]} refused by the slave: {exc} "
                      f"(range [{t.minimum:g}, {t.maximum:g}] {t.unit})")
                return 1
            now = _read(m, e)
            print(f"{e.name} = {now:g} {e.tunable.unit} (taken at the runtime's next tick)")
        else:   # watch
            for i in range(args.count or 10**12):
                vals = [f"{n}={_read(m, entries[n]):g}" for n in names]
                print(f"{time.monotonic():.3f} " + " ".join(vals), flush=True)
                if i + 1 < (args.count or 10**12):
                    time.sleep(args.period_s)
    except KeyboardInterrupt:
        pass
    finally:
        _disconnect(m)
    return 0


def _unlocked(m, resource: str) -> bool:
    """Unlock ``resource`` ("calpag", "daq") if the slave has it locked; False: locked and no key."""
    m.getStatus()                                   # pyXCP's cached protection status: the slave's now
    if not m.getCurrentProtectionStatus()[resource]:
        return True
    if m.seed_n_key_function is None:
        return False
    m.cond_unlock(resource)
    return True


def _disconnect(m) -> None:
    """DISCONNECT; refused (ERR_ACCESS_LOCKED) while another master's DAQ runs: then just leave."""
    from pyxcp.types import XcpResponseError   # deferred: pyxcp
    try:
        m.disconnect()
    except XcpResponseError:
        pass
    m.__exit__(None, None, None)


def register(sub):
    p = sub.add_parser("a2l", help="the A2L file of the XCP-on-CAN slave (calibration values, measurements)")
    p.add_argument("--controller", choices=CONTROLLER_NAMES, default="dt_nmpc", help="the controller's image")
    p.add_argument("--out", type=Path, default=None, help="A2L file to write (default: runs/CONTROLLER.a2l)")
    _map_args(p)
    p.set_defaults(func=cmd_a2l)

    p = sub.add_parser("cal", help="XCP master: list, get, set or watch the runtime's values (`hil run --xcp`)")
    p.add_argument("action", choices=("list", "get", "set", "watch"))
    p.add_argument("names", nargs="*", metavar="NAME", help="value names (`list`); for set: NAME VALUE")
    p.add_argument("--controller", choices=CONTROLLER_NAMES, default="dt_nmpc", help="the runtime's controller")
    p.add_argument("--period-s", type=float, default=0.1, help="watch: sampling period [s]")
    p.add_argument("--count", type=int, default=None, help="watch: this many samples (default: until Ctrl-C)")
    _map_args(p)
    add_bus_arguments(p)
    p.set_defaults(func=cmd_cal)
