"""A run's parameter overrides (``launch.sh --params FILE``, :mod:`dsn_system.params`): checked
against the run, read by every node after its shipped YAML and before the run's ``-p``."""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys

import pytest
import yaml

from dsn_runtime.runtime import cached_scenario
from dsn_system.params import load_overrides, ParamsError, with_overrides, write_overrides
from dsn_system.run import run_nodes

from helpers import PAPER

REPO = Path(__file__).resolve().parents[1]
PREFIX = Path(sys.prefix)


@pytest.fixture(scope='module')
def specs():
    return run_nodes(PAPER, cached_scenario(str(PAPER)), seed=1, record=True, out_dir='/x',
                     bag_dir='/x/bag')


def _file(tmp_path: Path, doc: object) -> Path:
    path = tmp_path / 'in.yaml'
    path.write_text(yaml.safe_dump(doc) if not isinstance(doc, str) else doc, encoding='utf-8')
    return path


def test_overrides_are_typed_as_the_shipped_defaults(tmp_path, specs):
    got = load_overrides(_file(tmp_path, {
        'robot': {'ros__parameters': {'probe_after': 60, 'answer_timeout': 2.5}},
        '/sensor_3': {'ros__parameters': {'consensus_budget': 0.4}},
        '/**': {'ros__parameters': {'probe_after': 30}}}), specs, PREFIX)
    assert got == {'robot': {'probe_after': 60.0, 'answer_timeout': 2.5},
                   'sensor_3': {'consensus_budget': 0.4}, '/**': {'probe_after': 30.0}}
    assert isinstance(got['robot']['probe_after'], float)


@pytest.mark.parametrize('doc, says', [
    ({'robott': {'ros__parameters': {'probe_after': 1.0}}}, "'robott' is not a node of this run"),
    ({'robot': {'probe_after': 1.0}}, "'robot' must map to {ros__parameters"),
    ({'robot': {'ros__parameters': {'probe_afte': 1.0}}}, 'robot.probe_afte: no such parameter'),
    ({'robot': {'ros__parameters': {'bounds': 'paper'}}}, 'launch.sh sets it for robot'),
    ({'/**': {'ros__parameters': {'seed': 3}}}, 'launch.sh sets it for recorder, sensor_1'),
    ({'robot': {'ros__parameters': {'probe_after': 'slow'}}}, "'slow' is of type str, the "
                                                              'parameter of type float'),
    ({'robot': {'ros__parameters': {'receipts': 1}}}, '1 is of type int, the parameter of type '
                                                       'bool'),
    ([1, 2], 'expected node names mapping to'),
    ('robot: [', 'not YAML'),
])
def test_a_file_that_does_not_fit_the_run_is_one_error(tmp_path, specs, doc, says):
    with pytest.raises(ParamsError, match='--params ') as err:
        load_overrides(_file(tmp_path, doc), specs, PREFIX)
    assert says in str(err.value) and '\n' not in str(err.value)


def test_every_node_reads_the_copy_after_its_shipped_file_and_before_the_runs_values(
        tmp_path, specs):
    copy = write_overrides({'robot': {'probe_after': 60.0}}, tmp_path / 'copy.yaml')
    for spec in with_overrides(specs, copy):
        argv = spec.argv(PREFIX)
        files = [argv[i + 1] for i, a in enumerate(argv) if a == '--params-file']
        assert files == [str(spec.params_file(PREFIX)), str(copy)]
        assert argv.index(str(copy)) < argv.index('-p')


def test_ros_applies_the_copy_over_the_shipped_file_and_the_runs_values_over_both(
        tmp_path, specs, ros_context):
    """What rclpy does with the argv: the robot node sees the file's ``probe_after`` (its
    shipped YAML says 2.0) and the run's ``bounds`` (the file may not set it; ``-p`` wins)."""
    from rclpy.node import Node
    robot = next(s for s in specs if s.name == 'robot')
    copy = write_overrides({'robot': {'probe_after': 60.0, 'answer_timeout': 3.0}},
                           tmp_path / 'copy.yaml')
    argv = with_overrides([robot], copy)[0].argv(PREFIX)
    ros = argv[argv.index('--ros-args'):] + ['-p', 'bounds:=paper']
    node = Node('robot', context=ros_context, cli_args=ros)
    try:
        got = {name: node.declare_parameter(name, default).value for name, default in
               (('probe_after', 2.0), ('answer_timeout', 1.0), ('bounds', 'tight'),
                ('mask_wait', 0.25))}
    finally:
        node.destroy_node()
    assert got == {'probe_after': 60.0, 'answer_timeout': 3.0, 'bounds': 'paper',
                   'mask_wait': 0.7}                          # mask_wait: the shipped YAML's


def test_the_prepare_step_refuses_a_bad_file_with_exit_2(tmp_path):
    bad = _file(tmp_path, {'robot': {'ros__parameters': {'seed': 1}}})
    res = subprocess.run([sys.executable, '-m', 'dsn_system.launch', 'prepare', str(PAPER),
                          str(tmp_path / 'cache'), '--out', str(tmp_path), '--params',
                          str(bad)], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert res.returncode == 2
    assert res.stdout.strip().startswith(f'--params {bad}: robot.seed: no such parameter')
    assert not (tmp_path / 'params.yaml').exists()
