"""Reading back what rerun recorded or a rerun viewer received (no tests here)."""

import collections
import time

import rerun as rr


def read_rrd(path):
    """{recording name: (application id, {entity: temporal rows}, {entity: {component: value}})}."""
    reader = rr.chunk.RrdReader(path)
    out = {}
    for store in reader.recordings():
        rows, static = collections.Counter(), collections.defaultdict(dict)
        temporal = collections.defaultdict(list)
        for c in reader.stream(store=store).to_chunks():
            rb = c.to_record_batch()
            cols = {n: rb.column(n).to_pylist() for n in rb.schema.names if ":" in n}
            for t in c.timeline_names:                      # durations as integer ns
                cols[t] = rb.column(t).cast("int64").to_pylist()
            if c.is_static:
                static[c.entity_path].update({k: v[-1] for k, v in cols.items()})
            else:
                rows[c.entity_path] += c.num_rows
                temporal[c.entity_path].append(cols)
        name = static["/__properties"].get("RecordingInfo:name", [store.recording_id])[0]
        out[name] = (store.application_id, rows, static, temporal)
    return out


def _received(path, ready, attempts=100):
    """The recordings the server saved, once ready(recordings) holds (it writes asynchronously);
    the last read otherwise (the assertions then say what is missing)."""
    recs = {}
    for _ in range(attempts):
        if path.exists():
            try:
                recs = read_rrd(path)
            except (RuntimeError, ValueError, OSError):
                recs = {}
            if ready(recs):
                return recs
        time.sleep(0.1)
    return recs


# --- live ---------------------------------------------------------------------------------------
