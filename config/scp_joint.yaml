# scp_ros: one joint driven by two antagonistic SCP bundles (ROS 2 params-file form).
# `/**` is shared by every node; each node also reads its own section below.
# Units: SI (m, N, s, rad, W, kg), temperatures in degC. Ranges: see README "Parameters".
/**:
  ros__parameters:
    joint_name: scp_joint
    sample_rate: 25.0            # Hz, the paper's DAQ rate

    # Controller's nominal model: Table I with c and lambda fixed (see README "Model").
    model:
      R: 3.4                     # ohm
      C_th: 7.81                 # J/degC
      lambda: 0.651              # W/degC (fan-cooled, tau = 12 s; Table I prints 0.03)
      b: 176.49                  # N s/m
      k: 319.0                   # N/m
      kappa: 3.0                 # N/(m degC), stiffness change per degC (assumed)
      c: 0.0798                  # N/degC (implied by the paper's K = 200 degC/rad; Table I prints 0.03)
      r: 0.025                   # m (Table I prints "0.025 mm", a unit typo)
      J: 1.2e-4                  # kg m^2 (0.1 m arm, 5 g arm, 10 g tip weight, pulley; assumed)
      T_amb: 25.0                # degC
      T_max: 80.0                # degC, the paper's limit
      V_supply: 30.0             # V
      P_max: 75.0                # W per bundle (30 V / 5 A supply shared)

    # Simulator's truth plant: what the controller does not know.
    plant:
      nominal: false             # true: plant == linear model, ideal sensors (tests)
      seed: 0
      kappa: 3.0                 # N/(m degC), true stiffening (may be negative)
      x0: 0.010                  # m, pretension
      theta_init: 0.0            # rad
      scale: {R: 1.0, C_th: 1.0, lambda: 1.0, b: 1.0, k: 1.0, c: 1.0, J: 1.0}
      mismatch: {C_th: 1.08, lambda: 0.90, R: 1.05, c: 0.93}   # bundle 2 on top of scale
      gravity: {tip_mass: 0.010, arm_mass: 0.005, arm_length: 0.1}
      convection_beta: 0.002     # 1/degC
      encoder_counts_per_rev: 2048
      ir: {lag_s: 0.10, noise_sigma_c: 0.15, resolution_c: 0.02}
      pwm_bits: 10

    # Simulated characterisation bench (`characterize`): protocols of the paper's section II.
    bench:
      rate_hz: 10.0              # Hz
      length_m: 0.105            # m, unstretched bundle length (strain reference)
      cubic: 13000.0             # N/m^3, k3 of F += k3 x^3 (third-order force-strain term)
      load_kg: 1.9               # kg, dynamic test load
      isometric_strain: 0.02     # fixed strain of the isometric test
      temperature_variation_c: 2.0   # degC, peak variation of a held temperature
      force_noise_n: 0.01        # N, load cell
      displacement_noise_m: 5.0e-6   # m, displacement sensor
      ambient_noise_c: 0.05      # degC, room thermometer
    # MPC + TDE (eq. 7-11) in SI units; weights re-derived (the paper's printed ones do not work in SI).
    mpc:
      N_p: 20                    # samples (paper: 20)
      solver: daqp               # daqp | osqp_direct | qpsolvers_daqp | qpsolvers_osqp | quadprog | proxqp
      weight_theta: 1.0e+7       # 1/rad^2, angle error (0.1 deg costs as much as 3.2 degC of sum error)
      weight_sum: 3.0            # 1/degC^2, temperature-sum error
      weight_u: 1.0e-4           # 1/W^2, heating power
      weight_du: 1.0             # 1/W^2, power change between samples (damps noise-driven chatter)
      temperature_margin: 1.0    # degC below T_max for eq. 10 and the horizon rows
      horizon_temperature_limit: true
      tde: true
      tde_filter_alpha: 0.1      # low-pass gain on the angle/velocity TDE estimate (1 = raw, as in the paper)
      tde_filter_alpha_thermal: 0.05   # low-pass gain on the temperature TDE estimate (IR noise)
      temperature_observer_gain: 0.1   # model-based observer on the IR readings (1 = readings as they are)
      observer_reading_tolerance: 0.5  # degC: eq. 10 never uses less than the reading minus this
      load_aware_sum: true       # sum target at least what the angle needs against the estimated load
      solver_tolerance: 1.0e-6   # W, accepted constraint violation of a solution

    # Safety layer in sensor_bridge (scp_ros/safety.py, plausibility.py): between pwm_cmd and the
    # device. Its limits and thermal model are its own copy, not model.*: at start-up model.R,
    # V_supply, P_max, C_th, lambda must agree within cross_check_tolerance (a typo such as
    # model.R: 34 stops the node with exit 2), model.T_max must not exceed safety.T_max.
    safety:
      R: 3.4                     # ohm
      V_supply: 30.0             # V
      P_max: 75.0                # W per bundle
      T_max: 80.0                # degC, the bundle's limit
      C_th: 7.81                 # J/degC   (thermal model of the cap and the plausibility monitor)
      lambda: 0.651              # W/degC
      T_amb: 25.0                # degC
      cross_check_tolerance: 0.1 # fraction model.* may differ from the values above
      T_amb_tolerance: 5.0       # degC: model.T_amb within this; a reading further below is a fault
      duty_max: 1.0              # effective bound: min(this, P_max R / V_supply^2) = 0.283
      T_cutoff: 80.0             # degC, mean of the last 3 readings: that bundle off, latched
      T_reset: 70.0              # degC, ~/reset refused while a bundle reads at or above this
      probation: 30.0            # s of heating after a sensor fault's reset, held by the power alone
      T_min_plausible: 5.0       # degC, a reading below is a sensor fault: zero heating
      command_timeout: 0.25      # s without pwm_cmd -> zero heating
      sensor_timeout: 0.25       # s without temperatures -> zero heating
      thermal_margin: 1.0        # degC below T_max for the one-sample thermal cap
      sensor_lag: 0.1            # s, typical IR lag (the bound and the ceiling)
      warning_period: 2.0        # s, throttle of repeated warnings
      output_edge: 0.2           # of Ts: a command this close to the next sample waits for it (wall clock)
      # plausibility monitor: a healthy rig lies in this box; a reading outside it is a fault
      plausibility_check: true   # false: readings trusted as they are (WARN; bench tests only)
      model_tolerance: 0.2       # C_th, lambda, R within +-20 %
      convection_beta: 0.003     # 1/degC extra convective cooling allowed
      ir_noise: 0.25             # degC, largest healthy IR noise sigma (0: stuck check off)
      noise_k: 4.0               # sigmas
      sensor_lag_max: 0.3        # s, slowest healthy IR lag (the thermal cap leads by it)
      envelope_window: 5.0       # s, oldest anchor of the envelope check
      anchor_spacing: 0.2        # s
      stuck_samples: 8           # unchanged readings while heating -> stuck
      stuck_band: 0.005          # degC
      idle_band: 2.0             # degC around T_amb where a constant reading at zero power is fine
      bound_samples: 6           # the true-temperature bound starts from a reading this old
      bound_overshoot: 0.5       # degC: that bound is held at or below T_max + this
      ceiling_window: 5.0        # s: identified gain: rigs from readings this young <= T_max + overshoot
      angle_check: true          # encoder angle against the readings (mechanical model.*)
      angle_gain_tolerance: 0.2  # c, k, kappa within +-20 %
      bundle_mismatch: 0.1       # c of one bundle against the other
      angle_tolerance: 1.0       # deg, load change, encoder, dynamics
      angle_window: 4.0          # s
      twin_tolerance: 0.3        # same power from the same temperature: rises within 30 %
      twin_min_rise: 2.0         # degC, rises compared from this size on

    # Host side of the serial link (scp_ros/serial_link.py, sensor_bridge backend: serial).
    serial:
      port: /dev/ttyACM0         # or the virtual device's symlink, e.g. /tmp/scp_ros_pty
      baud: 115200
      reconnect_period: 1.0      # s between attempts to reopen a vanished port
      hello_timeout: 3.0         # s to wait for the version answer (Arduino boots ~2 s on open)
      hello_period: 0.5          # s, hello repeated until answered
      write_timeout: 0.5         # s, a write blocked this long -> treated as unplugged
      stale_timeout: 1.0         # s without a valid frame -> treated as unplugged
      duty_ceiling: -1.0         # duty ceiling sent to the device after each handshake; -1 = the device's own

    # The simulator as a serial device on a pty (scp_ros/virtual_device.py, plant_sim device: serial_pty).
    virtual_device:
      link: ''                   # symlink to create for the pty slave ('' = none)
      timeout: 0.25              # s, device watchdog: no duty frame -> outputs off
      lockstep: false            # one sample frame per answered duty frame
      trip_temperature: 82.0     # degC, the device's own latched over-temperature trip (as the firmware)
      trip_hysteresis: 10.0      # degC, a reset frame clears a trip only below trip - this
      duty_ceiling_max: 0.2833   # the device's duty ceiling, default and maximum (as the firmware)

    # The shipped firmware on an emulated ATmega328P wired to the truth plant (scp_ros/firmware_rig.py,
    # plant_sim device: firmware; build: make -C firmware && make -C firmware/emulator).
    firmware:
      elf: ''                    # '' = firmware/build/scp_device.elf of this checkout
      emulator: ''               # '' = firmware/emulator/build/scp_rig_emu of this checkout
      link: ''                   # symlink to the emulated UART0 pty ('' = one in a temporary directory)
      slice: 0.001               # s of emulated time between exchanges with the truth plant
      hold_timeout: 2.0          # s wall, lockstep: hold after a sample frame for the duty frame

    # ROS 2 nodes (issue 4): each node reads its own section (plant_sim: sim.*), so a command-line
    # `-p sim.duration:=20` overrides these (a `/**/<node>` section would win over -p).
    sim:
      lockstep: false            # true: /clock + wait for each sample's command (repeatable runs)
      lockstep_timeout: 2.0      # s wall; then the sample is held with zero heating (counted)
      recorder_lag: 200          # samples the recorder may fall behind before lockstep holds (0: never)
      duration: 0.0              # s sim time; 0 = run forever
      device: topic              # topic | serial_pty | firmware
      wait_for_nodes: ''         # nodes that must report ready first, e.g. sensor_bridge,mpc_controller
      start_delay: 0.5           # s wall after the graph is ready
      disturbance: none          # none | paper (the TDE experiment's d_k)
      device_timeout: 0.25       # s wall without device/pwm -> zero heating (firmware's watchdog)
    sensor_bridge:
      backend: topic             # topic | serial
      command_timeout: 0.5       # s wall without pwm_cmd -> zero heating
      watchdog_rate: 10.0        # Hz
      start_armed: true          # false: zero heating until `ros2 service call .../sensor_bridge/enable std_srvs/srv/SetBool "{data: true}"`
    mpc_controller:
      pairing_wait: 0.02         # s wall to wait for the temperatures of a joint_states stamp
      sensor_timeout: 0.5        # s: older sensor data -> zero heating, ERROR
      max_sample_gap: 5.0        # sample periods; a stamp going back or jumping further resets buffers, estimators
      wait_for_setpoint: false   # report ready only with a setpoint (scripts: true with a setpoint node)
      deadline_fraction: 1.0     # step longer than this x sample period = deadline miss
    setpoint:
      preview_s: 10.0            # s of trajectory per message (> MPC horizon + period_s)
      period_s: 2.0              # s between trajectory messages
    recorder:
      path: run                  # output bag directory (must not exist): run/run.mcap + metadata.yaml
      profile: ''                # the run's profile name (for `plot BAG`'s steady-state windows)
