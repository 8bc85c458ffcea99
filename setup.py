from setuptools import find_packages, setup

setup(
    name="latte_ros",
    version="0.1.0",
    description="LiDAR point-cloud pre-labelling for ROS 2: sensor fusion, one-click boxes, tracking (LATTE)",
    license="Apache-2.0",
    packages=find_packages(include=["latte_ros", "latte_ros.*"]),
    package_data={"latte_ros": ["config/*.yaml", "config/*.xml", "config/*.txt", "models/*.onnx"]},
    data_files=[("share/latte_ros", ["package.xml"])],
    python_requires=">=3.11",
    install_requires=["numpy", "scipy", "rosbags", "filterpy", "onnxruntime", "opencv-python-headless", "PyYAML",
                      "kiss-icp"],
    entry_points={
        "console_scripts": [
            "latte-ros = latte_ros.cli:main",
            "latte-ros-player = latte_ros.nodes.player:main",
            "latte-ros-ground-segmentation = latte_ros.nodes.ground_segmentation:main",
            "latte-ros-click-to-box = latte_ros.nodes.click_to_box:main",
            "latte-ros-box-tracker = latte_ros.nodes.box_tracker:main",
            "latte-ros-image-fusion = latte_ros.nodes.image_fusion:main",
            "latte-ros-label-recorder = latte_ros.nodes.label_recorder:main",
        ],
    },
)
