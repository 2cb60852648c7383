from setuptools import find_packages, setup

package_name = 'dsn_runtime'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools', 'dsn_core', 'dsn_msgs_py'],
    zip_safe=True,
    maintainer='dsn_nav maintainers',
    maintainer_email='maintainers@users.noreply.dsnnav.example',
    description=('dsn_nav node runtime: the lock-step node base, executor loop, '
                 'start-up gate and scenario cache.'),
    license='Apache-2.0',
    extras_require={
        'test': ['pytest'],
    },
)
