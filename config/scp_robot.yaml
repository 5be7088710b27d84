# scp_ros: a two-joint arm (elbow, wrist), each joint driven by two antagonistic SCP bundles,
# served by one graph of multi-joint nodes (ROS 2 params-file form).
# A key missing here takes its default, which is the value in config/scp_joint.yaml. A key under
# /** is shared by every joint; a section named after a joint overrides it for that joint alone.
# Topics: one joint_states, pwm_cmd, device/* ... with a row per joint, and per joint
# <joint>/bundle_i/temperature and <joint>/setpoint/{angle,stiffness,temperature_offset}.
#   scripts/start_graph.sh --config config/scp_robot.yaml --ns /arm -- --angle-deg 5 --stiffness 0.45
#   ros2 topic pub --once /arm/wrist/setpoint/angle std_msgs/msg/Float64 "{data: -0.05}"   # rad
/**:
  ros__parameters:
    joints: [elbow, wrist]
    sample_rate: 25.0            # Hz, one DAQ clock for the robot
    elbow:
      plant:
        seed: 1                  # its own sensor noise
    wrist:
      model:
        J: 0.8e-4                # kg m^2: a shorter, lighter link than the elbow's
      plant:
        seed: 2
        gravity: {tip_mass: 0.005, arm_mass: 0.004, arm_length: 0.07}
