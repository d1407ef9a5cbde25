#!/usr/bin/env python3
"""Install the data_files of setup.py (ament index markers, package.xml files,
`ros2 run` executables) into a prefix.

`pip install -e .` (editable) installs no data_files, so tools/setup_env.sh calls
this script to put them into the virtual environment. Then, with
AMENT_PREFIX_PATH=<venv>, ament_index_python.get_package_prefix('walker_sim')
returns the venv and <venv>/lib/walker_sim/sim exists, as in a colcon install.
Executables get their `#!/usr/bin/env python3` line replaced by the prefix's
interpreter (like pip does for console scripts).

Usage: install_ament_files.py --prefix PREFIX [--python PYTHON] [--list]
"""

import argparse
import os
import runpy
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def setup_kwargs(root=ROOT):
    """Return the keyword arguments setup.py passes to setuptools.setup()."""
    import setuptools

    captured = {}
    original = setuptools.setup
    setuptools.setup = lambda **kwargs: captured.update(kwargs)
    old_cwd = os.getcwd()
    old_argv = sys.argv
    try:
        os.chdir(root)
        sys.argv = ['setup.py', '--name']
        runpy.run_path(str(Path(root) / 'setup.py'), run_name='__main__')
    finally:
        setuptools.setup = original
        os.chdir(old_cwd)
        sys.argv = old_argv
    return captured


def data_files(root=ROOT):
    """[(destination directory relative to the prefix, [source path relative to root])]."""
    return [(dest, list(srcs)) for dest, srcs in setup_kwargs(root).get('data_files', [])]


def install(prefix, python=None, root=ROOT):
    prefix = Path(prefix)
    installed = []
    for dest, sources in data_files(root):
        target_dir = prefix / dest
        target_dir.mkdir(parents=True, exist_ok=True)
        for src in sources:
            src_path = Path(root) / src
            target = target_dir / src_path.name
            data = src_path.read_bytes()
            executable = os.access(src_path, os.X_OK)
            if executable and python and data.startswith(b'#!'):
                first, _, rest = data.partition(b'\n')
                if b'python' in first:
                    data = b'#!' + os.fsencode(python) + b'\n' + rest
            if not (target.exists() and target.read_bytes() == data):
                tmp = target.with_name(target.name + '.tmp')
                tmp.write_bytes(data)
                shutil.copymode(src_path, tmp)
                os.replace(tmp, target)
            installed.append(target)
    return installed


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--prefix')
    parser.add_argument('--python', default=None, help='interpreter to write into the #! line of executables')
    parser.add_argument('--list', action='store_true', help='only list the data_files')
    args = parser.parse_args(argv)
    if args.list:
        for dest, sources in data_files():
            for src in sources:
                print('%s -> %s/' % (src, dest))
        return 0
    if not args.prefix:
        parser.error('--prefix is required')
    for path in install(args.prefix, args.python):
        print(path)
    return 0


if __name__ == '__main__':
    sys.exit(main())
