#!/usr/bin/env python3
"""Writes the JSON/protocol seed corpora of tests/fuzz (corpus/protocol, corpus/header,
corpus/manifest, corpus/config_json). The model_json and particles_h5 seeds are a real model
made by the client's builder (see docs/FUZZING.md, "Seeds"). Run from anywhere; the output is
committed, so rerun only when the protocol changes.

The messages are the requests the client sends (docs/PROTOCOL.md), frames joined by the
3-byte separator of fuzz_support.hpp.
"""
import hashlib
import json
import os

HERE = os.path.dirname(os.path.abspath(__file__))
SEP = b"\0|\0"
SHA = hashlib.sha256(b"model").hexdigest()
JOB = "0123456789ab"

files = [{"path": "model.json", "size": 2412, "sha256": SHA},
         {"path": "particles.h5", "size": 31810, "sha256": hashlib.sha256(b"p").hexdigest()}]
requests = {
    "ping": {"req": 1},
    "submit": {"req": 2, "client": "alice@host", "key": "k-1", "name": "bar",
               "spec": {"ranks": 2, "threads": 1, "decomp": [1, 1, 2]}, "files": files},
    "upload_chunk": {"req": 3, "job": JOB, "path": "model.json", "offset": 0},
    "list": {"req": 4, "after": JOB},
    "status": {"req": 5, "job": JOB},
    "events": {"req": 6, "job": JOB, "after": 0, "max": 100, "wait_ms": 1000},
    "cancel": {"req": 7, "client": "alice@host", "key": "c-1", "job": JOB},
    "restart": {"req": 8, "client": "alice@host", "key": "r-1", "job": JOB},
    "close": {"req": 9, "job": JOB},
    "manifest": {"req": 10, "job": JOB, "after": "frames/a.h5"},
    "chunk_get": {"req": 11, "job": JOB, "path": "run.json", "offset": 0, "length": 4096,
                  "sha256": SHA},
    "log_read": {"req": 12, "job": JOB, "stream": "stdout", "attempt": 1, "offset": 0,
                 "max": 65536},
    "shutdown": {"req": 13},
}


def write(folder, name, data):
    path = os.path.join(HERE, "corpus", folder)
    os.makedirs(path, exist_ok=True)
    with open(os.path.join(path, name), "wb") as f:
        f.write(data)


for kind, header in requests.items():
    frames = [b"DLSM/1", kind.encode(), json.dumps(header).encode()]
    if kind == "upload_chunk":
        frames.append(b"{\"format\": \"dlsm-model\"")
    write("protocol", kind, SEP.join(frames))
    write("header", kind + ".json", json.dumps(header).encode())
write("protocol", "reply_error", SEP.join([b"DLSM/1", b"error", json.dumps(
    {"req": 1, "code": "invalid_field", "message": "header.job: missing", "field": "header.job"}).encode()]))

write("manifest", "submit.json", json.dumps(files).encode())
write("manifest", "results.json", json.dumps([
    {"path": "run.json", "size": 120, "sha256": "", "complete": False},
    {"path": "frames/frame_000000.rank_0000.h5", "size": 8192, "sha256": SHA, "complete": True},
    {"path": "frames/geometry.rank_0000.h5", "size": 4096, "sha256": SHA}]).encode())

write("config_json", "nested.json", json.dumps(
    {"a": [1, 2.5, -3e-7], "b": {"c": [True, False, None], "d": "text \u00e9"}, "format": "x"}).encode())
write("config_json", "numbers.json", b'{"a": 1e308, "b": -0, "cd": 18446744073709551615, "e": [1,2,3]}')

# One large seed per JSON target (about 20 KiB): libFuzzer starts its length limit at the
# largest seed, so that long keys, names and tokens are tried from the first minute.
many = [{"path": "data/part_%04d.bin" % i, "size": i * 1000, "sha256": SHA} for i in range(200)]
large = dict(requests["submit"], files=files + many)
write("protocol", "submit_large", SEP.join([b"DLSM/1", b"submit", json.dumps(large).encode()]))
write("header", "submit_large.json", json.dumps(large).encode())
write("manifest", "large.json", json.dumps(files + many).encode())
write("config_json", "large.json", json.dumps({"a": many, "b": {"c": "x" * 2000}}).encode())

# A submit with the scheduler's fields (issue 22: the Slurm backend), every one of them set.
slurm = dict(requests["submit"], spec={
    "ranks": 4, "threads": 2, "nodes": 2, "time": "1-00:30:00", "partition": "debug",
    "account": "proj-1", "qos": "normal", "mem_per_cpu": "2G", "continue": 2,
    "sbatch": {"exclusive": "", "constraint": "ib&avx2"}})
write("protocol", "submit_slurm", SEP.join([b"DLSM/1", b"submit", json.dumps(slurm).encode()]))
write("header", "submit_slurm.json", json.dumps(slurm).encode())

# A long string value (4,000 bytes) in a request: refused for its length, and one mutation away
# from a long key or a long malformed token.
long_after = {"req": 4, "after": "x" * 4000}
write("protocol", "list_long", SEP.join([b"DLSM/1", b"list", json.dumps(long_after).encode()]))
write("header", "list_long.json", json.dumps(long_after).encode())
