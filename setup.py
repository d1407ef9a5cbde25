"""walker_testbed: one Python distribution, four ament packages.

The Python packages walker_sim, walker_daq and walker_analysis are installed
as one distribution. The data_files below additionally register
walker_testbed, walker_sim, walker_daq and walker_analysis in the ament index
(share/ament_index/resource_index/packages/<pkg> and share/<pkg>/package.xml)
and install the `ros2 run` executables lib/<pkg>/<exe> (AMENT_PACKAGES below), so that
in a colcon/ament install `ros2 run walker_sim sim`, `ros2 run walker_daq record` and the
others work. The console scripts (walker, walker-*) go to bin/ as usual.
"""

import glob

from setuptools import find_packages, setup

DISTRIBUTION = 'walker_testbed'

# Ament packages provided by this distribution, with their `ros2 run` executables
# (installed into lib/<package>/ from scripts/).
AMENT_PACKAGES = {
    'walker_sim': ['scripts/sim'],
    'walker_daq': ['scripts/daq', 'scripts/record', 'scripts/replay', 'scripts/bag'],
    # (walker_analysis' record, replay and bag: the old names of walker_daq's, with a deprecation warning)
    'walker_analysis': [
        'scripts/monitor',
        'scripts/analysis',
        'scripts/postprocess',
        'scripts/stability',
        'scripts/foxglove',
        'scripts/identify',
        'scripts/walker_analysis/record',
        'scripts/walker_analysis/replay',
        'scripts/walker_analysis/bag',
    ],
}

# Other files of each ament package, installed to share/<pkg>/<folder>/: launch files, ROS parameter files
# (ros__parameters, for --params-file), the Foxglove layout.
SHARE_FILES = {
    'walker_sim': {'config': sorted(glob.glob('walker_sim/config/sim_*.yaml'))},
    'walker_daq': {'config': ['walker_daq/config/daq_hm2l_q8.yaml']},
    'walker_analysis': {
        'foxglove': ['walker_analysis/foxglove/walker_layout.json'],
        'launch': sorted(glob.glob('walker_analysis/launch/*.launch.xml')),
        'config': sorted(glob.glob('walker_analysis/config/*.yaml')),
    },
}


def _data_files():
    files = [
        ('share/ament_index/resource_index/packages', ['resource/' + DISTRIBUTION]),
        ('share/' + DISTRIBUTION, ['package.xml']),
    ]
    for pkg, executables in AMENT_PACKAGES.items():
        files.append(('share/ament_index/resource_index/packages', ['resource/' + pkg]))
        files.append(('share/' + pkg, ['resource/manifests/%s/package.xml' % pkg]))
        if executables:
            files.append(('lib/' + pkg, list(executables)))
        for folder, paths in SHARE_FILES.get(pkg, {}).items():
            files.append(('share/%s/%s' % (pkg, folder), list(paths)))
    return files


setup(
    name=DISTRIBUTION,
    version='0.1.0',
    description='Passive dynamic walker testbed: simulator, data acquisition and gait analysis',
    license='Apache-2.0',
    python_requires='>=3.10',
    packages=find_packages(
        include=[
            'walker_ros',
            'walker_ros.*',
            'walker_sim',
            'walker_sim.*',
            'walker_daq',
            'walker_daq.*',
            'walker_analysis',
            'walker_analysis.*',
        ],
        exclude=['test', 'test.*', '*.test', '*.test.*', '*.tests', '*.tests.*'],
    ),
    package_data={'walker_sim': ['params/*.yaml'], 'walker_daq': ['config/*.yaml']},
    include_package_data=False,
    data_files=_data_files(),
    install_requires=[
        'numpy',
        'scipy',
        'numba',
        'rosbags',
        'matplotlib',
        'pyyaml',
        'dask',
        'distributed',
        'foxglove-sdk',
    ],
    extras_require={'test': ['pytest', 'pytest-timeout', 'pytest-xdist']},
    zip_safe=False,
    entry_points={
        'console_scripts': [
            'walker = walker_sim.cli:main',
            'walker-sim = walker_sim.nodes.sim_params:main',
            'walker-monitor = walker_analysis.nodes.monitor_params:main',
            'walker-daq = walker_daq.nodes.daq_params:main',
            'walker-calibrate = walker_daq.calibrate_cli:main',
            'walker-analysis = walker_analysis.nodes.analysis_params:main',
            'walker-record = walker_daq.nodes.recorder_params:main',
            'walker-replay = walker_daq.nodes.replay_params:main',
            'walker-bag = walker_daq.bag_cli:main',
            'walker-postprocess = walker_analysis.postprocess.cli:main',
            'walker-stability = walker_analysis.stability.cli:main',
            'walker-foxglove = walker_analysis.nodes.foxglove_params:main',
            'walker-identify = walker_analysis.identification.cli:main',
        ],
    },
)
