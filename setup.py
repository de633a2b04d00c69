import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'audio_pouring'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'), glob('config/*.yaml')),
        (os.path.join('share', package_name, 'models'), glob('models/*')),
    ],
    package_data={package_name: ['models/*']},
    install_requires=['setuptools', 'numpy', 'scipy', 'soundfile', 'PyYAML', 'tqdm', 'matplotlib', 'torch'],
    zip_safe=True,
    maintainer='audio_pouring team',
    maintainer_email='audio-pouring@example.com',
    description='Closed-loop robotic pouring by sound (PouringNet) for ROS 2 Jazzy.',
    license='MIT',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'audio-pouring = audio_pouring.cli:main',
        ],
    },
)
