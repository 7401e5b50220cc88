"""The manual against the code: every executable of setup.py has a home in docs/ (the index
of docs/executables.md links it), that home names every option of its ``--help``, and every
parameter a node declares is in the parameter tables with the nodes that declare it; the
user-facing shell scripts' options are in their homes too, and node_graph.md's usage blocks
are the scripts' own.

Options come from the executables' own argparse parsers (``build_parser()``, or the parser
``main(['--help'])`` builds, caught before it parses); parameters from the nodes themselves,
constructed in-process on a private rclpy context and destroyed at once (no graph runs).
"""
from __future__ import annotations

import argparse
import ast
import importlib
import inspect
import re
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / 'docs'
INDEX_PAGE = DOCS / 'executables.md'
INDEX_HEADING = 'every-executable'
PARAMS = (DOCS / 'node_graph.md', 'parameters')
STANDALONE_PARAMS = (DOCS / 'observer_on_your_vessel.md', 'parameters')
PAPER = ROOT / 'config' / 'paper_formation.yaml'
BAG = ROOT / 'bags' / 'paper_ecdo_5s'

#: ROS's own parameters of every node (not the project's to document)
BUILTIN_PARAMETERS = {'use_sim_time', 'start_type_description_service'}
#: executables whose argparse parser is not their module's: ``bag_player --play``
PARSER_OF = {'bag_player': 'vessel_formation.nodes.any_bag_player'}

LINK = re.compile(r'\]\(([^)#\s]*)(?:#([^)\s]*))?\)')
FENCE = re.compile(r'^\s*(```|~~~)')
HEADING = re.compile(r'^(#{1,6})\s+(.*?)\s*#*\s*$')
NAME = re.compile(r'`([A-Za-z_][A-Za-z0-9_]*)`')


# ------------------------------------------------------------------ the manual's structure
def _setup_table(name: str) -> dict[str, str]:
    """A literal dict of setup.py (which cannot be imported: it calls setup())."""
    tree = ast.parse((ROOT / 'setup.py').read_text(encoding='utf-8'))
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == name for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError(f'setup.py: no {name}')


EXECUTABLES = _setup_table('EXECUTABLES')
BUILTIN_OBSERVERS = list(_setup_table('OBSERVERS'))


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r'[^\w\- ]', '', heading.strip().lower())
    return text.replace(' ', '-')


def sections(page: Path) -> dict[str, str]:
    """Every heading's anchor -> its section's text (to the next heading of its level or
    higher); '' -> the whole page. Lines in code fences are never headings."""
    lines = page.read_text(encoding='utf-8').splitlines()
    heads: list[tuple[int, int, str]] = []          # (line, level, anchor)
    seen: dict[str, int] = {}
    fenced = False
    for i, line in enumerate(lines):
        if FENCE.match(line):
            fenced = not fenced
            continue
        m = HEADING.match(line)
        if m and not fenced:
            base = slug(m.group(2))
            n = seen.get(base, 0)
            seen[base] = n + 1
            heads.append((i, len(m.group(1)), base if n == 0 else f'{base}-{n}'))
    out = {'': '\n'.join(lines)}
    for j, (start, level, anchor) in enumerate(heads):
        end = next((s for s, lv, _ in heads[j + 1:] if lv <= level), len(lines))
        out[anchor] = '\n'.join(lines[start:end])
    return out


def section(page: Path, anchor: str) -> str:
    found = sections(page)
    assert anchor in found, f'{page.relative_to(ROOT)}: no section #{anchor}'
    return found[anchor]


def table_rows(text: str) -> list[list[str]]:
    """The body rows of the markdown tables in ``text``, as stripped cells."""
    rows = []
    for line in text.splitlines():
        if not line.startswith('|') or re.match(r'^\|[\s:|-]+\|$', line):
            continue
        rows.append([c.strip() for c in line.strip().strip('|').split('|')])
    return [r for r in rows if r and r[0] != 'parameter' and r[0] != 'executable']


def index() -> dict[str, list[tuple[Path, str]]]:
    """executable -> the sections (page, anchor) the index of executables.md links it to."""
    out: dict[str, list[tuple[Path, str]]] = {}
    for row in table_rows(section(INDEX_PAGE, INDEX_HEADING)):
        names = NAME.findall(row[0])
        assert len(names) == 1, f'executables.md index: a row must name one executable: {row}'
        links = [((INDEX_PAGE.parent / target) if target else INDEX_PAGE, anchor or '')
                 for cell in row[1:] for target, anchor in LINK.findall(cell)]
        assert names[0] not in out, f'executables.md index: {names[0]} listed twice'
        out[names[0]] = links
    return out


def home_text(name: str) -> str:
    """The text of every section the index links ``name`` to."""
    homes = index().get(name)
    assert homes, f'{name}: not in the index of docs/executables.md (#{INDEX_HEADING})'
    return '\n'.join(section(page, anchor) for page, anchor in homes)


def mentions(text: str, word: str) -> bool:
    """``word`` (an option or a name) stands in ``text`` as a whole token."""
    return re.search(rf'(?<![\w-]){re.escape(word)}(?![\w-])', text) is not None


# ------------------------------------------------------------------ the executables' options
class _Caught(Exception):
    """Raised by a patched parse_args with the parser ``main`` built."""


def parser_of(name: str) -> argparse.ArgumentParser | None:
    """The argparse parser behind ``ros2 run vessel_formation <name>`` (None: a node with no
    options of its own, only ROS arguments)."""
    module_name, func = EXECUTABLES[name].split(':')
    module = importlib.import_module(PARSER_OF.get(name, module_name))
    if hasattr(module, 'build_parser'):
        return module.build_parser()
    if module_name.startswith('vessel_formation.nodes.'):
        assert 'ArgumentParser' not in inspect.getsource(module), \
            f'{name}: builds a parser but has no build_parser() for this test to read'
        return None
    original = argparse.ArgumentParser.parse_args

    def catch(self: argparse.ArgumentParser, *args: Any, **kwargs: Any) -> Any:
        raise _Caught(self)

    argparse.ArgumentParser.parse_args = catch            # type: ignore[method-assign]
    try:
        getattr(module, func)(['--help'])
    except _Caught as caught:
        return caught.args[0]
    finally:
        argparse.ArgumentParser.parse_args = original     # type: ignore[method-assign]
    raise AssertionError(f'{name}: main(["--help"]) parsed no arguments')


def options(parser: argparse.ArgumentParser) -> Iterator[str]:
    """Every option ``--help`` shows (long forms; short ones only where there is no long),
    sub-commands' too; hidden ones (help=SUPPRESS) and --help itself left out."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from options(sub)
        elif action.option_strings and action.help != argparse.SUPPRESS \
                and not isinstance(action, argparse._HelpAction):
            long = [o for o in action.option_strings if o.startswith('--')]
            yield from long or action.option_strings


@pytest.mark.parametrize('name', sorted(EXECUTABLES))
def test_every_option_of_every_executable_is_in_its_home(name: str) -> None:
    text = home_text(name)
    assert mentions(text, f'`{name}`') or mentions(text, name), \
        f'{name}: its documentation (the index\'s links) does not name it'
    parser = parser_of(name)
    found = list(options(parser)) if parser is not None else []
    missing = [o for o in found if not mentions(text, o)]
    homes = ', '.join(p.name + (f'#{a}' if a else '') for p, a in index()[name])
    assert not missing, f'{name}: options of --help not documented in {homes}: {missing}'


def test_the_index_lists_exactly_the_executables() -> None:
    listed = set(index())
    assert listed == set(EXECUTABLES), \
        f'executables.md index: missing {sorted(set(EXECUTABLES) - listed)}, ' \
        f'unknown {sorted(listed - set(EXECUTABLES))}'


# ------------------------------------------------------------------ the shell scripts
#: each user-facing script of scripts/ -> its home (page, section anchor); test.sh passes its
#: options to pytest and setup.sh has none
SCRIPT_HOMES = {'run_formation.sh': (DOCS / 'node_graph.md', 'the-scripts'),
                'replay_reestimate.sh': (DOCS / 'node_graph.md', 'the-scripts'),
                'reproduce_paper.sh': (DOCS / 'results.md', '')}
SCRIPT_OPTION = re.compile(r'(?<![\w-])--[a-z][a-z-]*')


def script_help(script: str) -> str:
    """What ``bash scripts/<script> --help`` prints (it starts nothing)."""
    done = subprocess.run(['bash', str(ROOT / 'scripts' / script), '--help'],
                          capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 0, f'{script} --help: exit {done.returncode}: {done.stderr}'
    return done.stdout + done.stderr


def script_usage(script: str) -> list[str]:
    """The usage lines of the script's ``--help``: from the first naming ``scripts/`` to the
    first blank one (prose below may name other programs' options, e.g. bag_player's)."""
    lines = script_help(script).splitlines()
    start = next(i for i, line in enumerate(lines) if 'scripts/' in line)
    end = next((i for i in range(start, len(lines)) if not lines[i].strip()), len(lines))
    return lines[start:end]


@pytest.mark.parametrize('script', sorted(SCRIPT_HOMES))
def test_every_option_of_every_script_is_in_its_home(script: str) -> None:
    page, anchor = SCRIPT_HOMES[script]
    text = section(page, anchor) if anchor else page.read_text(encoding='utf-8')
    found = sorted(set(SCRIPT_OPTION.findall('\n'.join(script_usage(script)))))
    assert found, f'{script} --help names no option: the pattern no longer reads it'
    missing = [o for o in found if not mentions(text, o)]
    where = page.name + (f'#{anchor}' if anchor else '')
    assert not missing, f'{script}: options of --help not documented in {where}: {missing}'


@pytest.mark.parametrize('script', ['run_formation.sh', 'replay_reestimate.sh'])
def test_the_scripts_usage_in_the_manual_is_the_scripts_own(script: str) -> None:
    """The usage block of node_graph.md is the one ``--help`` prints, line for line."""
    usage = [line[2:] for line in script_usage(script)]      # --help indents it by two
    doc = section(*SCRIPT_HOMES[script]).splitlines()
    at = next((i for i, line in enumerate(doc) if line == usage[0]), None)
    assert at is not None, f'node_graph.md#the-scripts: no usage line {usage[0]!r}'
    assert doc[at:at + len(usage)] == usage, \
        f'node_graph.md#the-scripts: the usage of {script} differs from its --help'


# ------------------------------------------------------------------ the nodes' parameters
ROLE_NODES = ('vessel_sim', 'disturbance_injector', 'observer', 'formation_controller')
#: the nodes column of node_graph.md's table: a word -> the nodes it means
GROUPS = {'all': {*ROLE_NODES, 'recorder', 'bag_player'}, 'role nodes': set(ROLE_NODES)}
STANDALONE = 'observer without scenario_file'


def _declared(node: Any) -> dict[str, str]:
    """The node's parameters (ROS built-ins left out) -> their descriptions; destroys it."""
    try:
        return {name: node.describe_parameter(name).description
                for name in node._parameters if name not in BUILTIN_PARAMETERS}
    finally:
        node.destroy_node()


@pytest.fixture(scope='module')
def declared(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, str]]:
    """node -> {parameter: description}, over every built-in observer method."""
    import domain_coordinator
    import rclpy
    from rclpy.parameter import Parameter

    from vessel_formation.nodes.bag_player import BagPlayerNode
    from vessel_formation.nodes.recorder import RecorderNode
    from vessel_formation.nodes.standalone_observer import StandaloneObserverNode
    from vessel_formation.nodes.vessel_nodes import VESSEL_NODES

    assert tuple(cls.NODE_NAME for cls in VESSEL_NODES) == ROLE_NODES
    out: dict[str, dict[str, str]] = {}

    def add(key: str, node: Any) -> None:
        out.setdefault(key, {}).update(_declared(node))

    scenario = [Parameter('scenario_file', value=str(PAPER))]
    tmp = tmp_path_factory.mktemp('manual')
    with domain_coordinator.domain_id() as domain:
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=int(domain))
        try:
            for cls in VESSEL_NODES:
                methods = BUILTIN_OBSERVERS if cls.NODE_NAME == 'observer' else [None]
                for m in methods:
                    extra = [Parameter('method', value=m)] if m else []
                    add(cls.NODE_NAME, cls(context=ctx, namespace='/vessel_1',
                                           parameter_overrides=scenario + extra))
            add('recorder', RecorderNode(context=ctx, parameter_overrides=scenario + [
                Parameter('out', value=str(tmp / 'bag'))]))
            add('bag_player', BagPlayerNode(context=ctx, parameter_overrides=[
                Parameter('bag', value=str(BAG))]))
            for m in BUILTIN_OBSERVERS:
                add(STANDALONE, StandaloneObserverNode(context=ctx, parameter_overrides=[
                    Parameter('model', value='paper_follower'), Parameter('method', value=m)]))
        finally:
            ctx.try_shutdown()
    return out


def _nodes_of(cell: str) -> set[str] | None:
    """The nodes a row of node_graph.md's table is about (None: the standalone observer's
    row, which points to its own page)."""
    if 'without `scenario_file`' in cell:
        return None
    nodes: set[str] = set()
    for item in (i.strip() for i in cell.split(',')):
        names = NAME.findall(item)
        if item in GROUPS:
            nodes |= GROUPS[item]
        elif len(names) == 1 and item == f'`{names[0]}`':
            nodes.add(names[0])
        else:
            raise AssertionError(f'node_graph.md parameters: unknown nodes {item!r} in {cell!r}')
    return nodes


def _names(cell: str) -> list[str]:
    """The parameters a table row names: the code words of its first cell, outside
    parentheses (a remark there, such as which methods a gain belongs to, names none)."""
    return NAME.findall(re.sub(r'\([^)]*\)', '', cell))


def documented() -> dict[str, set[str]]:
    """node -> the parameters the tables document for it."""
    out: dict[str, set[str]] = {}
    for row in table_rows(section(*PARAMS)):
        nodes = _nodes_of(row[1])
        for node in ([STANDALONE + ' (pointer)'] if nodes is None else nodes):
            out.setdefault(node, set()).update(_names(row[0]))
    for row in table_rows(section(*STANDALONE_PARAMS)):
        out.setdefault(STANDALONE, set()).update(_names(row[0]))
    return out


def test_every_node_executable_is_checked(declared: dict[str, dict[str, str]]) -> None:
    nodes = {n for n, t in EXECUTABLES.items() if t.startswith('vessel_formation.nodes.')}
    assert nodes - {'vessel_nodes'} <= set(declared), \
        f'node executables whose parameters this test does not read: {nodes - set(declared)}'


def test_every_declared_parameter_has_a_description(
        declared: dict[str, dict[str, str]]) -> None:
    bare = sorted(f'{node}: {p}' for node, ps in declared.items() for p, d in ps.items()
                  if not d.strip())
    assert not bare, f'parameters declared without a description: {bare}'


@pytest.mark.parametrize('node', [*ROLE_NODES, 'recorder', 'bag_player', STANDALONE])
def test_the_parameter_tables_are_the_declared_parameters(
        node: str, declared: dict[str, dict[str, str]]) -> None:
    table = documented()
    page = (STANDALONE_PARAMS if node == STANDALONE else PARAMS)[0].name
    have, doc = set(declared[node]), table.get(node, set())
    missing = sorted(have - doc)
    assert not missing, f'{node}: declared parameters missing from {page}#parameters: {missing}'
    unknown = sorted(doc - have)
    assert not unknown, f'{node}: {page}#parameters lists parameters it does not declare: ' \
                        f'{unknown}'
    if node == STANDALONE:
        pointer = sorted(table.get(STANDALONE + ' (pointer)', set()) - have)
        assert not pointer, f'node_graph.md#parameters: the standalone observer\'s row names ' \
                            f'parameters it does not declare: {pointer}'
