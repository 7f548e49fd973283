"""docs/protocols.md: it exists, every function it cites exists, and the library points to it."""
from __future__ import annotations

import importlib
import re

from graspsr_lib import paths

PROTOCOLS = paths.REPO_ROOT / "docs" / "protocols.md"
#: A citation: `grasp.cornell.read_rectangles`, `sr.experiments.DIV2K_CONVENTION`, `paths.display_path`.
CITATION = re.compile(r"`((?:grasp|sr|robot|report|common|runner)\.[A-Za-z_][\w.]*|paths\.\w+)`")


def _resolve(dotted: str) -> object:
    """The object named by ``dotted`` under ``graspsr_lib`` (longest importable module prefix, then attributes)."""
    parts = dotted.split(".")
    for split in range(len(parts), 0, -1):
        try:
            target = importlib.import_module("graspsr_lib." + ".".join(parts[:split]))
        except ModuleNotFoundError:
            continue
        for name in parts[split:]:
            target = getattr(target, name)
        return target
    raise ModuleNotFoundError(dotted)


def test_every_function_cited_in_protocols_exists() -> None:
    cited = sorted(set(CITATION.findall(PROTOCOLS.read_text())))
    assert len(cited) > 40  # the page cites the code of each convention
    missing = []
    for dotted in cited:
        try:
            _resolve(dotted)
        except (ModuleNotFoundError, AttributeError) as error:
            missing.append(f"{dotted} ({error})")
    assert not missing, f"docs/protocols.md cites names that do not exist: {missing}"


def test_the_repository_points_to_docs_not_to_a_folder_outside_it() -> None:
    sources = [*(paths.REPO_ROOT / "graspsr_lib").rglob("*.py"), *(paths.REPO_ROOT / "notebooks").glob("*.py"),
               paths.REPO_ROOT / "README.md", paths.REPO_ROOT / "data" / "README.md"]
    outside = [str(p.relative_to(paths.REPO_ROOT)) for p in sources if "shared/notes/" in p.read_text()]
    assert not outside, f"files citing ../shared/notes (absent from a clone): {outside}"
    assert "docs/protocols.md" in (paths.REPO_ROOT / "README.md").read_text()
