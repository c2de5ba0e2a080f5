"""seeme_ros: an ament_python package (colcon on a full ROS 2 install) that also installs with pip into a venv."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "seeme_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    # The shipped checkpoint travels inside the Python package, so every install finds it next to the code.
    package_data={PACKAGE: ["checkpoints/*/*.json", "checkpoints/*/*.safetensors"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/config/model", glob("config/model/*.yaml")),
        (f"share/{PACKAGE}/config/data", glob("config/data/*.yaml")),
        (f"share/{PACKAGE}/config/train", glob("config/train/*.yaml")),
        (f"share/{PACKAGE}/msg", glob("msg_schemas/msg/*.msg")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="seeme_ros developers",
    maintainer_email="seeme-ros@users.noreply.github.com",
    description="Live SEE-ME estimation of a headset wearer's 3D body from the interactee and the scene, on ROS 2.",
    license="Apache-2.0",
    python_requires=">=3.10",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "seeme_node = seeme_ros.ros.node:main",
            "seeme_lifecycle_node = seeme_ros.ros.lifecycle_node:main",
            "seeme-train = seeme_ros.cli.train:main",
            "seeme-eval = seeme_ros.cli.eval:main",
            "seeme-convert = seeme_ros.cli.convert:main",
            "seeme-replay = seeme_ros.cli.replay:main",
            "seeme-record = seeme_ros.cli.record:main",
            "seeme-bag = seeme_ros.cli.bag:main",
            "seeme-demo = seeme_ros.cli.demo:main",
            "seeme-bench = seeme_ros.cli.bench:main",
        ],
    },
)
