# Table I of the paper, verbatim, as a model section (actuator mass 22 g is not a model input).
# Kept for reference: with c = 0.03 N/degC and lambda = 0.03 W/degC (no fans) this model can hold
# at most c (T_max - T_amb) / (2 k r) = 5.9 deg and needs 260 s to cool, so it cannot reproduce
# the paper's 10 deg steps or its 0.1 Hz sine. The pulley radius is printed "0.025 (mm)"; 0.025 m
# is the only reading under which the joint moves at all. J, T_amb, T_max, V_supply and P_max are
# not in Table I and take the same assumed values as config/scp_joint.yaml.
/**:
  ros__parameters:
    joint_name: scp_joint
    sample_rate: 25.0
    model:
      R: 3.4
      C_th: 7.81
      lambda: 0.03
      b: 176.49
      k: 319.0
      kappa: 3.0
      c: 0.03
      r: 0.025
      J: 1.2e-4
      T_amb: 25.0
      T_max: 80.0
      V_supply: 30.0
      P_max: 75.0
    # the safety layer's own thermal model has to match (no fans)
    safety:
      lambda: 0.03
