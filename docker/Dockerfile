# For users with a real ROS 2 Jazzy install: build the workspace on the official image and use
# `ros2 run` / `ros2 launch` as usual. (Not used by CI: these machines have no Docker engine.)
#   docker build -f docker/Dockerfile -t us-scan .
#   docker run --rm -it us-scan ros2 run us_sim_bridge sim_node
FROM ros:jazzy
SHELL ["/bin/bash", "-c"]
RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-pip python3-venv python3-numpy python3-scipy python3-yaml python3-opencv \
    && rm -rf /var/lib/apt/lists/*
# Python packages that Debian/ROS do not ship at the versions we use (torch: CPU build).
RUN pip3 install --break-system-packages --no-cache-dir \
        --extra-index-url https://download.pytorch.org/whl/cpu \
        torch==2.13.0 monai==1.6.1 cvxopt==1.3.3 pybullet==3.2.7 pin==4.1.0 rosbags==0.11.9 \
        threadpoolctl==3.8.0 matplotlib tqdm
WORKDIR /ws
COPY ros2_ws/src src
RUN source /opt/ros/jazzy/setup.bash && colcon build --symlink-install
# The usscan command line (study, scenarios, launch, topics, echo, ...).
COPY tools tools
RUN pip3 install --break-system-packages --no-cache-dir --no-deps -e tools/usscan
RUN echo "source /opt/ros/jazzy/setup.bash && source /ws/install/setup.bash" >> /root/.bashrc
CMD ["bash"]
