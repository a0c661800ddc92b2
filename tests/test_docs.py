"""The documentation: the generated references match the code, the README stays short and starts
with the two commands CI runs, and every relative link in README.md and docs/*.md resolves."""

from __future__ import annotations

import dataclasses
import functools
import importlib.util
import re
import sys
from pathlib import Path
from types import ModuleType

import pytest

from rtdpd.cli import build_parser
from rtdpd.config import Config

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _gen_docs() -> ModuleType:
    spec = importlib.util.spec_from_file_location("gen_docs", ROOT / "tools" / "gen_docs.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["gen_docs"] = module
    spec.loader.exec_module(module)
    return module


gen_docs = _gen_docs()


@functools.cache
def _pages() -> dict[str, str]:
    """The generated pages, rendered once for the tests that read them (the checks render anew)."""
    return dict(gen_docs.render())


def test_generated_references_match_the_code() -> None:
    assert gen_docs.stale() == [], "run tools/gen_docs.py and commit docs/configuration.md and docs/cli.md"


def test_check_command_passes_in_process(capsys: pytest.CaptureFixture[str]) -> None:
    assert gen_docs.main(["--check"]) == 0
    assert capsys.readouterr().err == ""


def test_check_flag_fails_on_a_drifted_page(tmp_path: Path) -> None:
    for page, text in _pages().items():
        (tmp_path / page).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / page).write_text(text, encoding="utf-8")
    assert gen_docs.stale(tmp_path) == []
    (tmp_path / gen_docs.CONFIG_PAGE).write_text("edited by hand\n", encoding="utf-8")
    assert gen_docs.stale(tmp_path) == [gen_docs.CONFIG_PAGE]


def test_generator_is_deterministic(monkeypatch: pytest.MonkeyPatch) -> None:
    first = _pages()  # rendered earlier in this process, under other state
    monkeypatch.setenv("COLUMNS", "37")
    assert gen_docs.render() == first
    text = "\n".join(first.values())
    assert str(ROOT) not in text and str(Path.home()) not in text


def _leaves(obj: object, prefix: str = "") -> list[str]:
    out: list[str] = []
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            out += _leaves(value, f"{prefix}{f.name}.")
        else:
            out.append(f"{prefix}{f.name}")
    return out


def test_configuration_reference_has_every_key_once() -> None:
    page = _pages()[gen_docs.CONFIG_PAGE]
    rows = re.findall(r"^\| `([^`]+)` \|", page, flags=re.M)
    assert rows == _leaves(Config())
    # the meaning of a key comes from its comment; the well-commented sections keep theirs
    assert "| `link.url` | string | `\"udpin://0.0.0.0:14540\"` |" in page
    assert re.search(r"^\| `payload.mass_kg` .*\| kg \|.*Table 1", page, flags=re.M)
    assert re.search(r"^\| `link.safe_offboard_loss_actions` .*refused: 0 \(Position\)", page, flags=re.M)


def _commands(parser: object, prefix: str = "rtdpd") -> list[str]:
    import argparse

    out: list[str] = []
    for action in parser._actions:  # type: ignore[attr-defined]
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out.append(f"{prefix} {name}")
                out += _commands(sub, f"{prefix} {name}")
    return out


def test_cli_reference_has_every_command_and_flag() -> None:
    page = _pages()[gen_docs.CLI_PAGE]
    headings = re.findall(r"^## (rtdpd.*)$", page, flags=re.M)
    assert headings == ["rtdpd", *_commands(build_parser())]
    for flag in ("--lambda", "--goal", "--takeoff", "--airframe", "--json", "--socket"):
        assert f"  {flag}" in page


def test_yaml_comments_reader() -> None:
    text = (
        "# file header\n"
        "sec:                # the section\n"
        "                    # and more of it\n"
        "  a: 1              # first\n"
        "                    # continued\n"
        '  s: "x # y"        # quoted hash\n'
        "  # introduces b\n"
        "  b: 2\n"
        "  c: 3\n"
    )
    notes = gen_docs.yaml_comments(text)
    assert notes == {
        "sec": "the section and more of it",
        "sec.a": "first continued",
        "sec.s": "quoted hash",
        "sec.b": "introduces b",
    }


# --------------------------------------------------------------------------- README


def _readme() -> str:
    return (ROOT / "README.md").read_text(encoding="utf-8")


def test_readme_is_short() -> None:
    assert len(_readme().splitlines()) <= 200


def test_readme_starts_with_the_two_commands() -> None:
    lines = _readme().splitlines()
    fences = [i for i, line in enumerate(lines) if line.startswith("```")]
    first_prose = next(i for i, line in enumerate(lines) if line.strip() and not line.startswith("#"))
    assert fences and fences[0] == first_prose, "the README's first content must be the commands block"
    block = lines[fences[0] + 1 : fences[1]]
    assert len(block) == 2
    assert "rtdpd demo" in block[0] and "pip install" in block[0]
    assert "pytest" in block[1] and "pip install" in block[1]


# --------------------------------------------------------------------------- links


def _anchors(text: str) -> set[str]:
    text = re.sub(r"^```.*?^```", "", text, flags=re.M | re.S)
    seen: dict[str, int] = {}
    out: set[str] = set()
    for heading in re.findall(r"^#{1,6} (.+?)\s*$", text, flags=re.M):
        slug = gen_docs._slug(heading.replace("`", ""))
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def _links(text: str) -> list[str]:
    text = re.sub(r"^```.*?^```", "", text, flags=re.M | re.S)
    text = re.sub(r"`[^`\n]*`", "", text)
    return re.findall(r"\]\(([^)\s]+)\)", text)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page: Path) -> None:
    broken = []
    for link in _links(page.read_text(encoding="utf-8")):
        if re.match(r"[a-z]+:", link):  # https:, mailto:
            continue
        target, _, anchor = link.partition("#")
        path = (page.parent / target).resolve() if target else page
        if not path.exists():
            broken.append(f"{link}: no such file")
        elif anchor and path.suffix == ".md" and anchor not in _anchors(path.read_text(encoding="utf-8")):
            broken.append(f"{link}: no heading #{anchor} in {path.name}")
    assert broken == [], f"{page.name}: {broken}"


def test_docs_pages_exist() -> None:
    names = {p.name for p in PAGES}
    for page in (
        "first-flight.md",
        "configuration.md",
        "cli.md",
        "model.md",
        "safety.md",
        "calibration.md",
        "development.md",
    ):
        assert page in names


# --------------------------------------------------------------------------- the README's layer map


def _layer_map() -> list[str]:
    text = _readme()
    section = text[text.index("## Architecture") :]
    block = section[section.index("```") + 3 :]
    block = block[: block.index("```")]
    return [m.group(1) for m in re.finditer(r"^rtdpd/([A-Za-z_]+)(?:\.py|/)", block, flags=re.M)]


def _rtdpd_imports(path: Path) -> set[str]:
    import ast

    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    return {name for name in out if name.startswith("rtdpd.")}


def test_readme_layer_map_is_true() -> None:
    order = _layer_map()
    package = ROOT / "rtdpd"
    top = sorted(p.name for p in package.iterdir() if p.is_dir() and (p / "__init__.py").exists())
    missing = [name for name in top if name not in order]
    assert missing == [], f"add these packages to the README's layer map: {missing}"
    wrong = []
    for path in sorted(package.rglob("*.py")):
        own = path.relative_to(package).parts[0].removesuffix(".py")
        if own not in order:
            continue
        for name in sorted(_rtdpd_imports(path)):
            target = name.split(".")[1]
            if target in order and order.index(target) > order.index(own):
                wrong.append(f"{path.relative_to(ROOT)} imports {name}")
    assert wrong == [], "a lower layer imports a higher one: " + "; ".join(wrong)


def test_type_names_cover_what_new_keys_may_use() -> None:
    import typing

    name = gen_docs._type_name
    assert name(float) == "number" and name(bool) == "boolean"
    assert name(int | None) == "integer or auto"
    assert name(tuple[int, ...]) == "list of integer"
    assert name(tuple[float, float]) == "list of 2 numbers"
    assert name(dict[str, float]) == "mapping of string to number"
    assert name(typing.Literal["a", "b"]) == 'one of "a", "b"'
    assert gen_docs._value({"COM_OBL_RC_ACT": 4}) == "{COM_OBL_RC_ACT: 4}"
    assert gen_docs._value(None) == "auto" and gen_docs._value((3, 4)) == "[3, 4]"
