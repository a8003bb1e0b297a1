# rosdep definitions for the pip packages particle_sim needs that ros/rosdistro does not define.
# Add them to rosdep once, then `rosdep install` resolves every key of package.xml:
#   echo "yaml file://$PWD/rosdep/particle_sim.yaml" | \
#     sudo tee /etc/ros/rosdep/sources.list.d/50-particle-sim.list && rosdep update
# Versions: requirements.txt pins the ones this project is tested with.
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-rerun-sdk-pip:
  debian:
    pip:
      packages: [rerun-sdk]
  ubuntu:
    pip:
      packages: [rerun-sdk]
python3-distributed-pip:
  debian:
    pip:
      packages: [distributed]
  ubuntu:
    pip:
      packages: [distributed]
python3-pyarrow-pip:
  debian:
    pip:
      packages: [pyarrow]
  ubuntu:
    pip:
      packages: [pyarrow]
