# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""config/array.schema.json: the shipped examples validate, and the schema and the loader agree."""

import copy
import json
from pathlib import Path
import re
import warnings

import jsonschema
import pytest
import yaml

from dynarray_ros.core.array_config import (ArrayConfigError, KNOWN_KEYS, parse_array_config,
                                            TUNING_SECTIONS)

ROOT = Path(__file__).resolve().parents[2]
SCHEMA_FILE = ROOT / 'config' / 'array.schema.json'
DOC_FILE = ROOT / 'docs' / 'array_file.md'


@pytest.fixture(scope='module')
def schema():
    data = json.loads(SCHEMA_FILE.read_text())
    jsonschema.Draft202012Validator.check_schema(data)
    return data


@pytest.fixture(scope='module')
def validator(schema):
    return jsonschema.Draft202012Validator(schema)


def array_files():
    """Every array file shipped in config/ (a YAML mapping with a ``microphones`` key)."""
    out = []
    for path in sorted((ROOT / 'config').glob('*.yaml')):
        doc = yaml.safe_load(path.read_text())
        if isinstance(doc, dict) and 'microphones' in doc:
            out.append(path)
    return out


def doc_example():
    """The complete example of docs/array_file.md: its ``yaml`` block following the 'complete example'."""
    text = DOC_FILE.read_text()
    blocks = re.findall(r'## A complete example.*?```yaml\n(.*?)```', text, flags=re.S)
    assert len(blocks) == 1, 'docs/array_file.md has one complete example'
    return yaml.safe_load(blocks[0])


def _resolve(schema, node):
    ref = node.get('$ref')
    if ref is None:
        return node
    target = schema
    for part in ref.lstrip('#/').split('/'):
        target = target[part]
    return target


def schema_mappings(schema):
    """Key path -> the property names of every object the schema describes ('microphones[]': each item)."""
    out = {}

    def walk(node, path):
        node = _resolve(schema, node)
        if node.get('type') == 'object' and 'properties' in node:
            out[path] = set(node['properties'])
            for key, sub in node['properties'].items():
                walk(sub, f'{path}.{key}' if path else key)
        elif node.get('type') == 'array' and 'items' in node:
            walk(node['items'], f'{path}[]')

    walk(schema, '')
    return out


def test_shipped_array_files_validate(validator):
    files = array_files()
    assert ROOT / 'config' / 'array.yaml' in files
    for path in files:
        doc = yaml.safe_load(path.read_text())
        errors = [e.message for e in validator.iter_errors(doc)]
        assert not errors, f'{path.name}: {errors}'
        parse_array_config(doc)


def test_documented_example_validates_and_loads(validator):
    doc = doc_example()
    validator.validate(doc)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        cfg = parse_array_config(doc)
    assert not cfg.warnings, cfg.warnings
    # the example shows every mount option: a marker of its own size and the optional offset default
    assert any(m.size is not None for m in cfg.microphones)
    assert set(doc.get('tuning', {})) <= set(TUNING_SECTIONS)


def test_loader_and_schema_know_the_same_keys(schema):
    in_schema = schema_mappings(schema)
    assert set(in_schema) == set(KNOWN_KEYS)
    for path, known in KNOWN_KEYS.items():
        assert in_schema[path] == set(known), path


def test_tuning_sections_are_listed_in_the_schema(schema):
    assert set(schema['properties']['tuning']['properties']) == set(TUNING_SECTIONS)


def _required_by_loader(doc, path):
    """Keys of the mapping at ``path`` whose removal the loader refuses as missing."""
    parts = path.replace('[]', '.0').split('.') if path else []
    required = set()
    for key in KNOWN_KEYS[path]:
        bad = copy.deepcopy(doc)
        target = bad
        for part in parts:
            target = target[int(part)] if isinstance(target, list) else target[part]
        if key not in target:
            continue
        del target[key]
        try:
            parse_array_config(bad)
        except ArrayConfigError as exc:
            if 'missing' in str(exc):
                required.add(key)
    return required


@pytest.mark.parametrize('path', ['', 'frames', 'camera', 'fiducials', 'grid'])
def test_required_keys_agree(schema, path):
    doc = yaml.safe_load((ROOT / 'config' / 'array.yaml').read_text())
    node = schema
    for part in filter(None, path.split('.')):
        node = _resolve(schema, node['properties'][part])
    assert set(node.get('required', ())) == _required_by_loader(doc, path)


def test_microphone_requirements_depend_on_the_mount(schema, validator):
    doc = yaml.safe_load((ROOT / 'config' / 'array.yaml').read_text())
    microphone = schema['$defs']['microphone']
    assert set(microphone['required']) == _required_by_loader(doc, 'microphones[]') - {'position'}
    assert microphone['then']['required'] == ['position']
    assert microphone['else']['required'] == ['fiducial_id']


def _mutated(doc, path, value):
    bad = copy.deepcopy(doc)
    keys = path.split('.')
    target = bad
    for k in keys[:-1]:
        target = target[int(k)] if isinstance(target, list) else target[k]
    last = int(keys[-1]) if isinstance(target, list) else keys[-1]
    if value is KeyError:
        del target[last]
    else:
        target[last] = value
    return bad


# a value either refuses: (key path, value); KeyError removes the key
BOTH_REFUSE = [
    ('sample_rate', 0), ('sample_rate', '11025'), ('packet_samples', 1.5), ('packet_samples', 0),
    ('packet_samples', 2 ** 20 + 1), ('packet_samples', True), ('speed_of_sound', 199.0),
    ('speed_of_sound', 501), ('frames', 'odom'), ('frames.world', ''), ('frames.base', 'base link'),
    ('camera.frame', KeyError), ('camera.position', [0, 1]), ('camera.orientation', [0, 0, 1]),
    ('camera.orientation', [0, 0, 'x', 1]), ('fiducials.size', 0), ('fiducials.dictionary', 7),
    ('microphones', []), ('microphones', {'name': 'a'}), ('microphones.0.channel', -1),
    ('microphones.0.channel', 0.5), ('microphones.0.mount', 'wall'), ('microphones.0.position', KeyError),
    ('microphones.0.fiducial_id', 3), ('microphones.0.offset', [0, 0, 0]), ('microphones.0.size', 0.1),
    ('microphones.2.fiducial_id', KeyError), ('microphones.2.fiducial_id', -1),
    ('microphones.2.position', [0, 0, 0]), ('microphones.2.size', -0.1), ('microphones.2.offset', [0, 0]),
    ('microphones.2', 'wireless_a'), ('microphones.1.name', 'robot right'), ('grid.resolution', 0),
    ('grid.min', [-3.0, -3.0]), ('grid.max', KeyError), ('tuning', 'fast'), ('tuning', {'speed': {}}),
    ('tuning', {'likelihood': 3}),
]


@pytest.mark.parametrize('path,value', BOTH_REFUSE, ids=[f'{p}={v!r}' for p, v in BOTH_REFUSE])
def test_schema_and_loader_refuse_the_same_values(validator, path, value):
    doc = _mutated(yaml.safe_load((ROOT / 'config' / 'array.yaml').read_text()), path, value)
    # the schema's error is about the changed key: at it, inside it, or at a mapping holding it
    changed = path.split('.')
    where = [[str(k) for k in e.absolute_path] for e in validator.iter_errors(doc)]
    assert where and all(w == changed[:len(w)] or changed == w[:len(changed)] for w in where), where
    with pytest.raises(ArrayConfigError):
        parse_array_config(doc)


# values both accept
BOTH_ACCEPT = [
    ('microphones.2.offset', KeyError), ('microphones.3.size', 0.08), ('microphones.3.channel', 7),
    ('grid.max', [3.0, 3.0, 0.0]), ('tuning', {}), ('tuning', {'likelihood': {}}), ('sample_rate', 48000),
    ('speed_of_sound', 200), ('packet_samples', 2 ** 20), ('fiducials.dictionary', 'DICT_APRILTAG_36h11'),
    ('frames.world', 'map'), ('camera.orientation', [-0.501, 0.5, -0.5, 0.5]),
]


@pytest.mark.parametrize('path,value', BOTH_ACCEPT, ids=[f'{p}={v!r}' for p, v in BOTH_ACCEPT])
def test_schema_and_loader_accept_the_same_values(validator, path, value):
    doc = _mutated(yaml.safe_load((ROOT / 'config' / 'array.yaml').read_text()), path, value)
    validator.validate(doc)
    assert parse_array_config(doc).warnings == []


def test_latency_is_a_non_negative_number_in_the_schema(validator):
    doc = yaml.safe_load((ROOT / 'config' / 'array.yaml').read_text())
    for value, valid in ((0.0, True), (0.004, True), (0, True), (-0.001, False), ('3ms', False)):
        assert validator.is_valid(_mutated(doc, 'microphones.2.latency', value)) is valid, value


def test_schema_refuses_unknown_keys_the_loader_only_warns_about(validator):
    doc = yaml.safe_load((ROOT / 'config' / 'array.yaml').read_text())
    for path in ('temperature_c', 'microphones.0.gain_db', 'grid.origin'):
        bad = _mutated(doc, path, 1)
        assert not validator.is_valid(bad)
        with pytest.warns(UserWarning, match='unknown key'):
            parse_array_config(bad)
