"""JSON-lines files as the model evaluation and the demo's plots read them (standard library only).

One reader for every script here, so that they all name a bad file the same way:
`PATH: WHAT: reason` for an unreadable file, `PATH:LINE: WHAT: reason` for a bad line.
"""
import json


def read_jsonl(path, fail, what="", check=None):
    """The rows of a JSON-lines file, blank lines skipped. fail(message) must not return (the
    scripts pass their sys.exit wrapper); it is called for an unreadable file, a line that is not
    JSON, and a row for which check(row) returns a message."""
    tag = f"{what}: " if what else ""
    rows = []
    try:
        with open(path, encoding="utf-8") as f:
            for n, line in enumerate(f, 1):
                if not line.strip():
                    continue
                try:
                    r = json.loads(line)
                except json.JSONDecodeError as e:
                    fail(f"{path}:{n}: {tag}not JSON ({e.msg})")
                problem = check(r) if check else None
                if problem:
                    fail(f"{path}:{n}: {tag}{problem}")
                rows.append(r)
    except OSError as e:
        fail(f"{path}: {tag}{e.strerror}")
    return rows
