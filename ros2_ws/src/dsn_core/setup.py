from glob import glob

from setuptools import find_packages, setup

package_name = 'dsn_core'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    package_data={package_name: ['py.typed']},
    install_requires=['setuptools', 'numpy', 'scipy', 'pyyaml', 'matplotlib', 'pillow'],
    zip_safe=True,
    maintainer='dsn_nav maintainers',
    maintainer_email='maintainers@users.noreply.dsnnav.example',
    description='ROS-free numpy/scipy core of dsn_nav.',
    license='Apache-2.0',
    extras_require={
        'test': ['pytest'],
    },
    entry_points={
        'console_scripts': [
            'dsn-nav = dsn_core.cli:main',
        ],
    },
)
