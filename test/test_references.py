# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0

"""
No dead references in the repository.

Every file a comment, docstring, document or test of the repository names exists in the
repository, and nothing cites an issue number or a path outside it (a reader who clones the
repository has neither the tracker nor anyone's machine).
"""
import os
from pathlib import Path
import re

ROOT = Path(__file__).resolve().parents[1]
SCANNED = ('.py', '.md', '.sh', '.cfg', '.yaml', '.xml')
SKIPPED_DIRS = {'.git', '.venv', 'venv', 'build', 'install', 'log', '__pycache__',
                '.pytest_cache', '.hypothesis', 'node_modules'}
#: extensions of the files a reference may name (outputs such as pictures or
#: CSV files named in examples, e.g. ``--plot FILE.png``, are not references)
NAMED = 'md|py|sh|yaml|yml|cfg|toml|txt|xml'
#: a path with a directory part, relative to the repository or to the file
PATH = re.compile(r'(?<![\w/.~$<-])((?:\.\.?/)*(?:[\w.-]+/)+[\w.-]+\.(?:' + NAMED + r'|png))\b')
#: a bare file name, such as the README (not a parameters or map file: those
#: are the user's, named in examples; the shipped ones are named by their path)
BARE_NAMED = 'md|py|sh|cfg|toml|txt|xml'
BARE = re.compile(r'(?<![\w/.-])([A-Za-z_][\w-]*\.(?:' + BARE_NAMED + r'))\b(?![\w/(])')
#: a hash and digits, or "issue" or "PR" and a number
ISSUE = re.compile(r'(?<![\w&#/])#\d+\b|\b(?:[Ii]ssues?|PR|pull request)\s+#?\d+\b')
#: a machine's own directories
MACHINE = re.compile(r'(?<![\w.])/(?:work|home|root|Users|tmp/bash_jobs)/')
#: a section of the design document named next to it
SECTION = re.compile(r'doc/design\.md[^"\n]{0,4}"([^"]+)"')
DESIGN_SECTIONS = {' '.join(line.lstrip('#').split())
                   for line in (ROOT / 'doc' / 'design.md').read_text().splitlines()
                   if line.startswith('#')}
#: where a built or installed tree puts the package's files (README, colcon)
GENERATED = ('install/', 'build/', 'log/', '~/', 'src/zshaper_ros/')


def walk():
    """os.walk over the repository's own tree (no environments, no builds)."""
    for dirpath, dirnames, filenames in os.walk(ROOT):
        dirnames[:] = [d for d in dirnames
                       if d not in SKIPPED_DIRS and not d.endswith('.egg-info')]
        yield dirpath, dirnames, filenames


def repository_files():
    for dirpath, _, filenames in walk():
        for name in filenames:
            if name.endswith(SCANNED):
                yield Path(dirpath) / name


def dead_references(text: str, where: Path, names: set) -> list:
    """
    Return what ``text`` names that the repository does not hold, or cites outside it.

    What ``text`` (the content of the file ``where``) names that the
    repository does not hold, or cites outside it.
    """
    bad = []
    for m in PATH.finditer(text):
        ref = m.group(1)
        if ref.startswith(GENERATED):
            continue
        if not ((ROOT / ref).exists() or (where.parent / ref).exists()):
            bad.append(ref)
        elif not (where.parent / ref).resolve().is_relative_to(ROOT) \
                and not (ROOT / ref).resolve().is_relative_to(ROOT):
            bad.append(ref)
    for m in BARE.finditer(text):
        if m.group(1) not in names:
            bad.append(m.group(1))
    bad += [m.group(1) for m in SECTION.finditer(text)
            if ' '.join(m.group(1).split()) not in DESIGN_SECTIONS]
    bad += [m.group(0) for m in ISSUE.finditer(text)]
    bad += [m.group(0) for m in MACHINE.finditer(text)]
    return bad


def test_the_scanner_finds_each_kind_of_dead_reference():
    """
    Check that the scanner finds each kind of dead reference.

    (The samples are assembled from pieces, so that this file itself
    names nothing.)
    """
    j = ''.join
    names = {'README.md', 'design.md', 'conftest.py'}
    here = Path(__file__)
    brief, missing, paper = j(('DESIGN', '.md')), j(('doc/missing', '.md')), j(('paper/z', '.md'))
    issue, hashed, word = j(('issue #', '2')), j(('#', '12')), j(('Issue ', '7'))
    machine = j(('/wo', 'rk/shared/x', '.md'))
    section = j(('doc/design', '.md ("No such', ' section")'))
    text = (f'see {brief} section 4; {issue} item 8; ({hashed}); {word}; {missing}; {paper}; '
            f'{machine}; {section}')
    found = dead_references(text, here, names)
    for ref in (brief, issue, hashed, word, missing, paper):
        assert ref in found, ref
    assert any(f.startswith('/wo') for f in found)
    assert 'No such section' in found
    fine = ('README.md, doc/design.md, ../README.md, conftest.py, [x](#the-plant), '
            '--plot FILE.png, install/zshaper_ros/share/zshaper_ros/config/shaper.yaml, '
            "rclpy.node, zshaper_ros.core.design, '#' + comment, colour #1f77b4, 2.5 s, "
            'doc/design.md ("Streaming and bumpless retuning")')
    assert dead_references(fine, here, names) == []


def test_no_file_names_a_missing_file_an_issue_or_a_machine_path():
    files = list(repository_files())
    names = {p.name for p in files} | {name for _, _, names in walk() for name in names}
    problems = {}
    for path in files:
        bad = dead_references(path.read_text(encoding='utf-8', errors='replace'), path, names)
        if bad:
            problems[str(path.relative_to(ROOT))] = sorted(set(bad))
    assert problems == {}
