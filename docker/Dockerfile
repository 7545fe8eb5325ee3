# Sinaflex master console kinematics on ROS 2 Jazzy (official image).
#   docker build -f docker/Dockerfile -t sinaflex-kinematics .
#   docker run --rm --net=host -e ROS_DOMAIN_ID=42 sinaflex-kinematics
FROM ros:jazzy-ros-base

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
WORKDIR /ws
COPY src/ src/

# The image runs the live node: the message and kinematics packages. (The offline analysis
# package needs PyPI-only bag libraries; it runs from scripts/setup on analysis machines.)
# Dependencies from the package.xml rosdep keys (numpy, yaml, launch, the msgs...).
RUN apt-get update \
 && rosdep update --rosdistro jazzy \
 && rosdep install --from-paths src/sinaflex_master_msgs src/sinaflex_master_kinematics \
      --ignore-src -y --rosdistro jazzy \
 && rm -rf /var/lib/apt/lists/*

RUN source /opt/ros/jazzy/setup.bash \
 && colcon build --packages-up-to sinaflex_master_kinematics --event-handlers console_direct+ \
      --cmake-args -DBUILD_TESTING=OFF \
 && source install/setup.bash \
 && python3 -c 'from sinaflex_master_kinematics.core.evaluation import compile_core; compile_core()'
# The last step fills numba's on-disk cache beside the installed core (as scripts/setup
# does), so that the container's node loads machine code at start instead of compiling it.

COPY docker/entrypoint.sh /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["ros2", "launch", "sinaflex_master_kinematics", "console_kinematics.launch.py"]
