"""ament_python build of vessel_formation: one console entry per executable."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'vessel_formation'

# executable name -> module:function; each lands in lib/vessel_formation/ (setup.cfg)
EXECUTABLES = {
    'simulate': 'vessel_formation.cli.simulate:main',
    'report': 'vessel_formation.cli.report:main',
    'paper_table': 'vessel_formation.cli.paper_table:main',
    'vessel_sim': 'vessel_formation.nodes.vessel_sim:main',
    'disturbance_injector': 'vessel_formation.nodes.disturbance_injector:main',
    'observer': 'vessel_formation.nodes.observer:main',
    'formation_controller': 'vessel_formation.nodes.formation_controller:main',
    'recorder': 'vessel_formation.nodes.recorder:main',
    'run_plan': 'vessel_formation.cli.run_plan:main',
    'reestimate': 'vessel_formation.cli.reestimate:main',
    'bag_repair': 'vessel_formation.cli.bag_repair:main',
    'bag_player': 'vessel_formation.nodes.bag_player:main',
    'replay_plan': 'vessel_formation.cli.replay_plan:main',
    'bench': 'vessel_formation.cli.bench:main',
    'sea_bench': 'vessel_formation.cli.sea_bench:main',
    'generate': 'vessel_formation.cli.generate:main',
    'study': 'vessel_formation.cli.study:main',
    'vessel_nodes': 'vessel_formation.nodes.vessel_nodes:main',
    'docs_tables': 'vessel_formation.cli.docs_tables:main',
    'tune': 'vessel_formation.cli.tune:main',
}

# observer name -> object reference, the same table as observers.BUILTIN_ENTRY_POINTS
# (test_observer_plugins checks they agree; setup.py cannot import the package)
OBSERVER_GROUP = 'vessel_formation.observers'
OBSERVERS = {
    'nonlinear_sign': 'vessel_formation.observers:NONLINEAR_SIGN_PLUGIN',
    'tsmo_sign': 'vessel_formation.observers:TSMO_SIGN_PLUGIN',
    'nonlinear': 'vessel_formation.observers:NONLINEAR_PLUGIN',
    'tsmo': 'vessel_formation.observers:TSMO_PLUGIN',
    'ecdo': 'vessel_formation.observers:ECDO_PLUGIN',
    'ftdo': 'vessel_formation.observers:FTDO_PLUGIN',
}

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', sorted(glob('config/*.yaml'))
                                         + sorted(glob('config/*.xml'))),
        ('share/' + PACKAGE + '/config/models', sorted(glob('config/models/*.yaml'))),
        ('share/' + PACKAGE + '/config/generated', sorted(glob('config/generated/*.yaml'))),
        # the node-graph scripts, found through the ament index (cli/runs.py), so graph runs
        # work from an install without the checkout
        ('share/' + PACKAGE + '/scripts', ['scripts/run_formation.sh',
                                           'scripts/replay_reestimate.sh']),
        ('share/' + PACKAGE + '/scripts/lib', ['scripts/lib/nodes.sh']),
        ('share/' + PACKAGE + '/scripts/fallback', ['scripts/fallback/ros2']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='vessel_formation maintainers',
    maintainer_email='maintainers@vessel-formation.dev',
    description='Formation control of surface vessels with finite-time disturbance estimation.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()],
        # the built-in observers register through the same group as plugins do
        # (docs/observer_plugins.md); the table is vessel_formation.observers.BUILTIN_ENTRY_POINTS
        OBSERVER_GROUP: [f'{name} = {target}' for name, target in OBSERVERS.items()],
    },
)
