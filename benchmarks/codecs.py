"""`dnmpc bench codecs`: size, accuracy and speed of every trajectory codec.

reduction is the compression factor [5.19], C = 1 - (q + overhead) / (n Np)
in bytes: the whole packet carrying the codec's payload against the raw
float64 trajectory (8 n np bytes). max_error is the 95th percentile over
plans of the largest absolute position error at the sender's sample times.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from benchmarks.trajectories import SOURCE, auv_plans
from bus.codecs import codec_from_spec
from bus.codecs.nn import NNCodec, NNLMCodec
from bus.packet import Packet, Plan, encode_packet

SPECS = ("raw64", "raw32", "f16", "cheb:5", "cheb:6", "cheb:7", "cheb:8", "nn:6", "nn:8", "nn:10", "nnlm:6", "nnlm:8",
         "nnlm:10")
NN_ITERATION_SETTINGS = (0, 20)  # besides the default: the accuracy each budget buys
NNLM_ITERATION_SETTINGS = (4, 8)
PLANS = 100
HORIZONS = (20, 40)


def packet_bytes(codec_id: int, param: int, payload: bytes, np_: int, n: int) -> int:
    plan = Plan(stamp=1234.5678, T=0.1, np=np_, n=n, codec_id=codec_id, codec_param=param, payload=payload)
    return len(encode_packet(Packet(agent_id=1, seq=100_000, plan=plan)))


def measure(codec, plans, setting: str) -> dict:
    times, states = plans[0]
    np_, n = states.shape
    codec.encode(times, states)  # warm-up: imports, caches
    enc, dec, errors = [], [], []
    for times, states in plans:
        t0 = time.perf_counter()
        payload = codec.encode(times, states)
        t1 = time.perf_counter()
        traj = codec.decode(payload, times, n)
        t2 = time.perf_counter()
        got = traj(times)
        enc.append(t1 - t0)
        dec.append(t2 - t1)
        errors.append(float(np.max(np.abs(got[:, :2] - states[:, :2]))))
    size = packet_bytes(codec.codec_id, codec.param, payload, np_, n)
    raw = 8 * n * np_
    return {
        "codec": codec.spec, "setting": setting, "n": n, "np": np_,
        "payload_bytes": len(payload), "bytes": size, "raw_bytes": raw,
        "reduction": round(1.0 - size / raw, 4),
        "max_error": float(np.percentile(errors, 95)),
        "encode_ms_p50": 1e3 * float(np.median(enc)), "encode_ms_p95": 1e3 * float(np.percentile(enc, 95)),
        "decode_ms_p50": 1e3 * float(np.median(dec)),
    }


def run(count: int = PLANS, horizons=HORIZONS) -> dict:
    rows = []
    for np_ in horizons:
        plans = auv_plans(count, np_)
        codecs = [(codec_from_spec(s), "default") for s in SPECS]
        codecs += [(NNCodec(8, iterations=k), f"iterations={k}") for k in NN_ITERATION_SETTINGS]
        codecs += [(NNLMCodec(8, iterations=k), f"iterations={k}") for k in NNLM_ITERATION_SETTINGS]
        for codec, setting in codecs:
            print(f"bench codecs: np={np_} {codec.spec} {setting}", file=sys.stderr)
            rows.append(measure(codec, plans, setting))
    return {"trajectories": SOURCE, "plans": count, "codecs": rows}


def table(result: dict) -> str:
    head = (f"{'codec':8} {'setting':14} {'np':>3} {'bytes':>6} {'reduction':>9} {'max_error':>10} "
            f"{'enc ms':>7} {'dec ms':>7}")
    lines = [f"trajectories: {result['trajectories']} ({result['plans']} plans per horizon)", head]
    for r in result["codecs"]:
        lines.append(
            f"{r['codec']:8} {r['setting']:14} {r['np']:>3} {r['bytes']:>6} {r['reduction']:>9.3f} "
            f"{r['max_error']:>10.2e} {r['encode_ms_p50']:>7.3f} {r['decode_ms_p50']:>7.3f}"
        )
    return "\n".join(lines)
