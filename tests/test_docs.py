"""The documentation follows the code: every configuration key is in the defaults table
of docs/model.md with the default the code has, and the links between the documents
resolve inside the repository."""
import dataclasses
import os
import re

import pytest

from ncdtruss import config as config_mod

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _read(rel):
    with open(os.path.join(ROOT, rel), encoding="utf-8") as f:
        return f.read()


def _defaults_table():
    """{key: [default cells]} from the table of docs/model.md's section "Defaults"."""
    text = _read("docs/model.md")
    section = text[text.index("## 17. Defaults"):]
    section = section[:section.index("\n## ", 5)]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        keys = re.findall(r"`([a-z_]+\.[a-z_0-9]+)`", cells[0]) if len(cells) >= 3 else []
        values = [v.strip().strip("*").replace("−", "-") for v in cells[1].split(", ")] if keys else []
        for k, key in enumerate(keys):
            rows[key] = values[k] if len(values) == len(keys) else cells[1]
    return rows


def _config_keys():
    cfg = config_mod.Config()
    for sec in dataclasses.fields(cfg):
        for f in dataclasses.fields(getattr(cfg, sec.name)):
            yield f"{sec.name}.{f.name}", getattr(getattr(cfg, sec.name), f.name)


def _same(doc, value):
    if isinstance(value, bool):
        return doc == str(value).lower()
    if isinstance(value, str):
        return doc == f'"{value}"'
    if isinstance(value, list):
        return doc == "[]" and value == []
    return float(doc) == float(value)


def test_every_key_is_documented_with_its_default():
    table = _defaults_table()
    missing = []
    wrong = []
    for key, value in _config_keys():
        if key not in table:
            missing.append(key)
        elif key != "load.targets" and not _same(table[key], value):
            wrong.append(f"{key}: docs {table[key]!r}, code {value!r}")
    assert not missing, f"keys missing from docs/model.md section 17: {missing}"
    assert not wrong, "defaults that differ between docs/model.md and ncdtruss/config.py: " + "; ".join(wrong)
    # and the table holds no key the code does not have
    extra = set(table) - {k for k, _ in _config_keys()}
    assert not extra, f"docs/model.md documents keys that do not exist: {sorted(extra)}"


def test_readme_names_every_key():
    readme = _read("README.md")
    absent = [key for key, _ in _config_keys() if key.split(".")[1] not in readme]
    assert not absent, f"README.md's configuration paragraph misses {absent}"


DOCS = ["README.md"] + [os.path.join("docs", f) for f in sorted(os.listdir(os.path.join(ROOT, "docs")))
                        if f.endswith(".md")]


@pytest.mark.parametrize("doc", DOCS)
def test_links_resolve_inside_the_repository(doc):
    text = _read(doc)
    assert "../shared" not in text and "MODEL.md" not in text, f"{doc} points outside the repository"
    here = os.path.dirname(os.path.join(ROOT, doc))
    broken = []
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
        if "://" in target:
            continue
        path = os.path.normpath(os.path.join(here, target))
        if not path.startswith(ROOT) or not os.path.exists(path):
            broken.append(target)
    assert not broken, f"{doc}: links to missing files {broken}"
