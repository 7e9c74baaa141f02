"""Peak memory of `magcal-cli calibrate` on a large ArduPilot DataFlash log, against the log's size.

    python benches/dataflash_memory.py [--megabytes 300] [--mix flight|imu] [--keep DIR]

Writes a DataFlash log of about that size from the format's own description (FMT messages, as
tests/data/dataflash/make_fixtures.py does), then runs `/usr/bin/time -v magcal-cli calibrate`
on it and prints the peak resident memory and its ratio to the file (the goal: below 2).

Two mixes of messages, per tick of 0.1 s:
- `flight` (the default), shaped as a real Copter log (log_0036 of ../shared/data/vehicle: IMU
  about a fifth of the bytes, the rest estimator and controller messages this reader skips):
  three compasses (MAG with an instance field), two IMUs at 40 Hz, ATT, GPS at 5 Hz, BAT, and
  twelve filler messages of 56 bytes (as NKF*, RATE, PID* are).
- `imu`, the reader's worst case: three compasses and four IMUs at 400 Hz, nothing skipped.

The compasses tumble through the whole sphere (450 mG, each its own hard iron), so the log
calibrates. Needs numpy; MAGCAL_CLI names the binary (default target/release/magcal-cli).
"""

import argparse
import os
import pathlib
import re
import subprocess
import sys
import tempfile

import numpy as np

SIZES = {"b": 1, "B": 1, "h": 2, "H": 2, "c": 2, "C": 2, "i": 4, "I": 4, "f": 4, "e": 4, "L": 4,
         "n": 4, "Q": 8, "q": 8, "d": 8, "N": 16, "Z": 64}
NUMPY = {"b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "c": "<i2", "C": "<u2", "i": "<i4", "I": "<u4",
         "f": "<f4", "e": "<i4", "L": "<i4", "Q": "<u8", "q": "<i8", "d": "<f8"}

TYPES = {
    "MAG": (65, "QBhhhhhhhhhBI", "TimeUS,I,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ,Health,S"),
    "IMU": (66, "QBffffffIIfBBHH", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz"),
    "ATT": (67, "QccccCCCC", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw"),
    "GPS": (68, "QBBIHBcLLeffffB", "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw,U"),
    "BAT": (69, "QBfffffcf", "TimeUS,Inst,Volt,VoltR,Curr,CurrTot,EnrgTot,Temp,Res"),
    "XKF1": (70, "QBccCfffffffccce", "TimeUS,C,Roll,Pitch,Yaw,VN,VE,VD,dPD,PN,PE,PD,GX,GY,GZ,OH"),
}


def fmt(kind, name, types, columns):
    length = 3 + sum(SIZES[c] for c in types)
    return b"\xa3\x95\x80" + bytes([kind, length]) + name.encode().ljust(4, b"\0") + \
        types.encode().ljust(16, b"\0") + columns.encode().ljust(64, b"\0")


def records(name, ticks, per_tick, fill):
    """`ticks * per_tick` messages of type `name` as an array of shape (ticks, per_tick, bytes)."""
    kind, types, columns = TYPES[name]
    dtype = np.dtype([("h0", "u1"), ("h1", "u1"), ("kind", "u1")] +
                     [(c, NUMPY[t]) for c, t in zip(columns.split(","), types)])
    a = np.zeros((ticks, per_tick), dtype=dtype)
    a["h0"], a["h1"], a["kind"] = 0xA3, 0x95, kind
    fill(a)
    return a.view(np.uint8).reshape(ticks, per_tick, dtype.itemsize)


def write(path, megabytes, mix):
    rng = np.random.default_rng(7)
    mag_rate = 1  # MAG messages per compass per tick (10 Hz)
    imus, imu_rate, fillers = (2, 4, 12) if mix == "flight" else (4, 40, 0)
    size = {name: 3 + sum(SIZES[c] for c in types) for name, (_, types, _) in TYPES.items()}
    per_tick = 3 * mag_rate * size["MAG"] + imus * imu_rate * size["IMU"] + size["ATT"] + size["GPS"] + \
        size["BAT"] + fillers * size["XKF1"]
    ticks = int(megabytes * 1e6 / per_tick)
    t_us = (np.arange(ticks, dtype=np.uint64) * 100_000 + 1_000_000)[:, None]
    hard = np.array([[150.0, -60.0, 90.0], [-20.0, 40.0, -10.0], [60.0, 80.0, -120.0]])

    def mag(a):
        a["TimeUS"] = t_us
        a["I"] = np.arange(3)
        u = rng.normal(size=(ticks, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        for i in range(3):
            raw = 450.0 * u + hard[i] + rng.normal(scale=1.0, size=(ticks, 3))
            for k, axis in enumerate("XYZ"):
                a[f"Mag{axis}"][:, i] = np.round(raw[:, k])
        a["Health"] = 1

    def imu(a):
        a["TimeUS"] = t_us + (np.arange(imus * imu_rate) // imus * (100_000 // imu_rate))[None, :]
        a["I"] = np.arange(imus * imu_rate) % imus
        for f in ("GyrX", "GyrY", "GyrZ"):
            a[f] = rng.normal(scale=0.1, size=a.shape)
        a["AccX"], a["AccY"], a["AccZ"] = 0.1, -0.2, -9.8
        a["T"] = 40.0

    def att(a):
        a["TimeUS"] = t_us
        a["Roll"], a["Pitch"], a["Yaw"] = 120, -80, (np.arange(ticks)[:, None] * 7) % 36000

    def gps(a):
        a["TimeUS"] = t_us
        a["Status"], a["NSats"], a["GWk"] = 3, 17, 2200
        a["GMS"] = (t_us // 1000).astype(np.uint32)
        a["Lat"], a["Lng"], a["Alt"] = -353626270, 1491653030, 58900

    def bat(a):
        a["TimeUS"] = t_us
        a["Volt"], a["Curr"] = 15.8, rng.uniform(2, 20, size=a.shape)

    def filler(a):
        a["TimeUS"] = t_us
        for f in ("VN", "VE", "VD", "PN", "PE", "PD"):
            a[f] = rng.normal(size=a.shape)

    parts = [records("MAG", ticks, 3 * mag_rate, mag), records("IMU", ticks, imus * imu_rate, imu),
             records("ATT", ticks, 1, att), records("GPS", ticks, 1, gps), records("BAT", ticks, 1, bat)]
    if fillers:
        parts.append(records("XKF1", ticks, fillers, filler))
    body = np.concatenate([p.reshape(ticks, -1) for p in parts], axis=1)
    with open(path, "wb") as out:
        out.write(fmt(128, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns"))
        for name, (kind, types, columns) in TYPES.items():
            out.write(fmt(kind, name, types, columns))
        out.write(body.tobytes())
    return ticks


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--megabytes", type=float, default=300.0)
    parser.add_argument("--mix", choices=("flight", "imu"), default="flight")
    parser.add_argument("--keep", type=pathlib.Path, help="write the log here and keep it")
    args = parser.parse_args()
    cli = os.environ.get("MAGCAL_CLI", "target/release/magcal-cli")
    with tempfile.TemporaryDirectory() as tmp:
        directory = args.keep or pathlib.Path(tmp)
        directory.mkdir(parents=True, exist_ok=True)
        log = directory / f"large-{args.mix}.bin"
        ticks = write(log, args.megabytes, args.mix)
        size = log.stat().st_size
        run = subprocess.run(["/usr/bin/time", "-v", cli, "calibrate", str(log), "-q", "--force",
                              "-o", str(directory / "large.json")], capture_output=True, text=True)
        if run.returncode != 0:
            sys.exit(f"magcal-cli failed: {run.stderr.strip().splitlines()[-25:]}")
        peak_kib = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", run.stderr).group(1))
        wall = re.search(r"Elapsed \(wall clock\) time.*: (\S+)", run.stderr).group(1)
        peak = peak_kib * 1024
        print(f"{args.mix} mix: {size / 1e6:.1f} MB log, {ticks * 3:,} compass readings; "
              f"peak resident {peak / 1e6:.1f} MB = {peak / size:.2f}x the file (goal < 2); wall {wall}")


if __name__ == "__main__":
    main()
