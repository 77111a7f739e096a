"""ament_python build of skobj_ros (colcon on a ROS install, or pip on a plain machine)."""

from glob import glob
import importlib.util
import sys

from setuptools import Extension, find_packages, setup

package_name = 'skobj_ros'


def console_scripts():
    """
    Return ``skobj_ros``, plus one script per tool of COMMANDS when colcon builds the package.

    colcon runs ``setup.py install`` (scripts go to lib/skobj_ros: ``ros2 run``
    names); pip builds a wheel (``bdist_wheel`` / ``editable_wheel`` /
    ``dist_info``) whose scripts land on PATH, where generic names such as
    ``train`` or ``demo`` do not belong: there only ``skobj_ros`` is made.
    """
    # Loaded by path: importing the package here would need its dependencies at build time.
    spec = importlib.util.spec_from_file_location('skobj_ros_commands',
                                                  package_name + '/__main__.py')
    commands = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(commands)
    wheel = any(cmd in sys.argv for cmd in ('bdist_wheel', 'editable_wheel', 'dist_info'))
    return commands.console_scripts(ros_executables=not wheel)


# The sparse stem kernel (see skobj_ros/backends/sparse_stem.py). Optional: without a C
# compiler the build goes on and inference uses the dense stem instead.
stem_kernel = Extension(
    package_name + '.backends._stem', sources=[package_name + '/backends/_stem.c'],
    # -fno-wrapv undoes Python's -fwrapv, which stops GCC vectorizing the index arithmetic.
    extra_compile_args=['-O3', '-fno-wrapv', '-fopenmp'], extra_link_args=['-fopenmp'],
    optional=True)

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + package_name + '/models', glob('models/*')),
        ('share/' + package_name + '/data', glob('data/*.mcap')),
    ],
    ext_modules=[stem_kernel],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='skobj_ros developers',
    maintainer_email='skobj-ros@example.com',
    description='Skeleton + object action recognition (PoseConv3D) for ROS 2.',
    license='Apache-2.0',
    # lib/skobj_ros/<tool> (setup.cfg install_scripts), so `ros2 run skobj_ros <tool>` works.
    entry_points={'console_scripts': console_scripts()},
)
