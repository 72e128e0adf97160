"""What a package index and a citation manager read: metadata, a package README with working links, the
citation file, and a changelog that names every version the benchmark's numbers depend on."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def test_the_metadata_names_authors_urls_and_classifiers():
    assert PROJECT["authors"] and all("name" in a for a in PROJECT["authors"])
    assert {"Homepage", "Documentation", "Changelog", "Issues"} <= set(PROJECT["urls"])
    assert all(url.startswith("https://") for url in PROJECT["urls"].values())
    assert "Programming Language :: Python :: 3.11" in PROJECT["classifiers"]
    assert PROJECT["license"] == "MIT"
    assert not any(c.startswith("License ::") for c in PROJECT["classifiers"])  # PEP 639: the SPDX field says it


def test_the_package_readme_has_only_absolute_links():
    text = (ROOT / PROJECT["readme"]).read_text()
    links = re.findall(r"\]\(([^)]+)\)", text) + re.findall(r"<img [^>]*src=\"([^\"]+)\"", text)
    assert all(link.startswith("https://") for link in links), links
    assert 'gym.make("MQME-Sweep-MediumStick-v0")' in text


def test_the_citation_file_cites_the_benchmark_and_the_paper():
    yaml = pytest.importorskip("yaml")
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["type"] == "software" and cff["authors"]
    assert cff["version"] == PROJECT["version"]
    paper = cff["preferred-citation"]
    assert paper["title"].startswith("Representation Alignment from Human Feedback for Cross-Embodiment")
    assert [a["family-names"] for a in paper["authors"]] == ["Mattson", "Aribandi", "Brown"]
    assert any(ref["title"].startswith("XIRL") for ref in cff["references"])


def test_the_changelog_names_every_current_version():
    from mqme_bench import data
    from mqme_bench.envs.render import RENDERER_VERSION
    from mqme_bench.results import SCHEMA_VERSION
    from mqme_bench.rewards import FORMAT_VERSION

    text = (ROOT / "CHANGELOG.md").read_text()
    assert f"## {PROJECT['version']}" in text
    assert re.search(rf"\| renderer \| {RENDERER_VERSION} \|", text)
    assert re.search(rf"\| results \| schema {SCHEMA_VERSION} \|", text)
    assert re.search(rf"\| reward artefacts \| format {FORMAT_VERSION} \|", text)
    for dataset_id in data.cards.dataset_ids():
        assert f"`{dataset_id}`" in text, dataset_id
    for schema in (ROOT / "leaderboard" / "schemas").glob("manifest-v*.schema.json"):
        assert f"manifest {schema.name.split('-v')[1].split('.')[0]}" in text
