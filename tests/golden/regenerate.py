"""Regenerate the golden outputs: ``python tests/golden/regenerate.py [CASE ...]``.

Writes ``tests/golden/<case>/config.toml`` (every key, pinned) on the first run of a case
and the outputs of the run. Only for changes that are meant to move the numbers.
"""
import json
import os
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from cases import CASES  # noqa: E402
from runner import outputs, run_case  # noqa: E402


def pinned_config(name, path):
    from ncdtruss import config

    cfg = config.load(None, CASES[name][0])
    with open(path, "w") as fh:
        fh.write(cfg.to_toml())


def main(names):
    for name in names or sorted(CASES):
        d = os.path.join(HERE, name)
        os.makedirs(d, exist_ok=True)
        cfg = os.path.join(d, "config.toml")
        if not os.path.exists(cfg):
            pinned_config(name, cfg)
        with tempfile.TemporaryDirectory() as tmp:
            out = os.path.join(tmp, "out")
            code = run_case(name, cfg, out)
            got = outputs(name, out)
        for old in os.listdir(d):
            if old != "config.toml":
                os.unlink(os.path.join(d, old))
        for rel, v in got.items():
            flat = rel.replace(os.sep, "__")
            with open(os.path.join(d, flat), "w") as fh:
                fh.write(v if isinstance(v, str) else json.dumps(v, indent=1, sort_keys=True) + "\n")
        print(f"{name}: exit {code}, {len(got)} files")


if __name__ == "__main__":
    main(sys.argv[1:])
