from glob import glob

from setuptools import find_packages, setup

package_name = 'dsn_plant_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools', 'numpy', 'dsn_core', 'dsn_msgs_py', 'dsn_runtime'],
    zip_safe=True,
    maintainer='dsn_nav maintainers',
    maintainer_email='maintainers@users.noreply.dsnnav.example',
    description='dsn_nav plant simulator node: a thin rclpy node around the dsn_core simulation.',
    license='Apache-2.0',
    extras_require={
        'test': ['pytest'],
    },
    entry_points={
        'console_scripts': [
            'plant_node = dsn_plant_sim.plant_node:main',
        ],
    },
)
