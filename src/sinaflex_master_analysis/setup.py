"""ament_python package: offline workspace and replay reports of the Sinaflex console."""

from setuptools import find_packages, setup

package_name = 'sinaflex_master_analysis'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    # The plotly.js bundles the reports embed (tools/plotly_bundles/build.sh), with their
    # licence.
    package_data={package_name: ['reports/js/*.min.js', 'reports/js/LICENSE.*']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools', 'numpy', 'matplotlib', 'tqdm'],
    zip_safe=True,
    maintainer='Sinaflex master console developers',
    maintainer_email='maintainers@sinaflex-console.org',
    description='Workspace sweeps and bag replays with dexterity reports for the Sinaflex '
                'master console.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'sinaflex-workspace = sinaflex_master_analysis.cli:main',
        ],
    },
)
