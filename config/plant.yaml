# Plant model parameters of the electromagnetic levitation conveyance rig.
#
# Loaded by maglev_model.params.load_params(path); installed to
# share/maglev_model/config/plant.yaml (nodes: plant_file = "" -> that copy).
# This is NOT a ros__parameters file. SI units everywhere.
# Sources: the thesis (../shared/seed/000_41c6b3111b6ce716.txt), digest in
# ../shared/SPEC.md. Write floats with a dot and a signed exponent
# (6.37e-2, 1.0e-3): YAML 1.1 reads "1e-3" as a string, which is rejected.

plant:
  m: 63.7e-3        # ball mass (kg), Table 2.1
  g: 9.80           # gravitational acceleration (m/s^2), Table 2.1
  R: 4.57           # coil resistance (ohm), Table 2.1
  X1: 5.00e-3       # nominal gap pole face - ball (m), Table 2.1
  I1: 0.764         # steady current (A), Table 2.1 -- cross-check only: the
                    #   model uses I_eq = X sqrt(m g / k) = 0.76498 A, (2.31)/(2.40)
  k: 5.53e-5        # magnetic force constant (N m^2/A^2), Table 2.1, (2.18)
  X0: 2.20e-3       # gap constant (m), Table 2.1, (2.18); X = X0 + X1
  Q: 8.45e-5        # inductance constant (H m), Table 2.1, (2.19)
  L0: 0.119         # leakage inductance (H), Table 2.1, (2.19)
  k_y: 15.7         # horizontal stiffness y (N/m), Table 2.1, (2.15)
  c_y: 7.97e-3      # horizontal damping y (N s/m), Table 2.1, (2.15)
  k_z: 15.7         # horizontal stiffness z (N/m), Table 2.1 (k_z = k_y), (2.16)
  c_z: 7.97e-3      # horizontal damping z (N s/m), Table 2.1 (c_z = c_y), (2.16)
  T: 1.00e-3        # slider velocity-loop time constant (s), Table 2.1, (2.23)

hall:
  # Non-linear model (3.16); units that balance (3.16): a V/A, b V, p m,
  # q and r 1/m, s dimensionless (Table 3.3 prints other, inconsistent units).
  a: 1.569          # Table 3.3
  b: 4.940e-2       # Table 3.3
  p: 2.394e-3       # Table 3.3
  q: 27.13          # Table 3.3 (q = r)
  r: 27.13          # Table 3.3 (q = r)
  s: 0.5204         # Table 3.3
  H1: [1.257, 1.256, 1.247, 1.251]   # steady voltages H11..H14 (V), Table 3.3
  spacing: 6.0e-3   # distance between adjacent Hall elements (m), Sec. 2.1 / SPEC 1
  per_sensor:
    # Per-sensor linear model (6.1). k[j][n] = k_{j+1,n+1} of Table 6.1 as
    # printed: rows = coefficient of dx (V/m), dy (V/m), dz (V/m), di (V/A);
    # columns = h1, h2, h3, h4 (values right after the constant-current step).
    k:
      - [-1.1367e+2, -1.2486e+2, -1.0301e+2, -1.1280e+2]   # k_1n, Table 6.1
      - [2.1337e+1, 2.4774e+1, -3.3994e+1, -3.3926e+1]     # k_2n, Table 6.1
      - [-3.7622e+1, 2.4310e+1, -3.2987e+1, 2.3538e+1]     # k_3n, Table 6.1
      - [1.5283, 1.5403, 1.5186, 1.5251]                   # k_4n, Table 6.1
    # The values in parentheses in Table 6.1 (measured after 10 min), informative.
    k_after_10min:
      - [-1.1157e+2, -1.2013e+2, -1.0211e+2, -1.1000e+2]
      - [2.2785e+1, 2.5978e+1, -3.2010e+1, -3.2202e+1]
      - [-3.5577e+1, 2.5632e+1, -3.1367e+1, 2.4836e+1]
      - [1.5283, 1.5403, 1.5186, 1.5251]                   # k_4n has no second value
    H_table_6_2: [1.1766, 1.2339, 1.1971, 1.1767]   # provisional steady voltages (V), Table 6.2
    H_table_6_3: [1.2398, 1.3017, 1.2507, 1.2320]   # re-measured under LQI (V), Table 6.3
    # Every y and z coefficient of Table 6.1 has the sign opposite to
    # (3.16)/(3.23), for all four sensors (horizontal axes turned by 180 deg
    # between Chapters 3 and 6). -1 maps Table 6.1 into this model's frame,
    # +1 uses it as printed. (Project decision, not in the source.)
    yz_sign: -1.0

scales:
  # The rig's I/O scales (SPEC 1, 10; thesis (2.1), (2.2)): what a code or a count of
  # the board means in SI. The one place of these numbers: the simulator's A/D and
  # encoder models, the board emulator and the driver all read them from here (their
  # plant_file). ADC/DAC codes are signed 16 bit: code c means c * full_scale / 32768 V.
  shunt_adc_full_scale: 10.0  # V, current channel input range +-10 V (DS1104): +-10 A
  hall_adc_full_scale: 10.0   # V, Hall channels +-10 V
  dac_full_scale: 10.0        # V, coil and slider speed outputs +-10 V
  shunt_resistance: 0.1       # ohm, coil current shunt (SPEC 1)
  shunt_amp_gain: 10.0        # V/V, AD524 differential amplifier (SPEC 10): 1 V per A at the A/D
  hall_adc_gain: 1.0          # V/V, A/D volts per volt of h: h of (3.16), Table 3.3 (~1.25 V) is the
                              #   value after the x10 AD524 amplifier (x10 of it would exceed +-10 V)
  coil_amp_gain: 1.0          # V/V, drive circuit: coil voltage per DAC volt (assumed unity: the
                              #   thesis applies e directly)
  encoder_cpr: 2048           # counts per screw revolution (2.1)
  screw_lead: 6.0e-3          # m/rev, ball screw (2.1)
  speed_rpm_per_volt: 500.0   # rpm/V, servo driver speed input (2.2): 20 V per m/s, 0.225 m/s -> 4.5 V

mechanics:
  # Extras that the source describes only qualitatively (assumptions of this
  # project, see maglev_model.dynamics). All vanish to first order at the
  # equilibrium; the defaults give exactly (2.14)-(2.23).
  horizontal_model: linear      # linear (2.15) | saturating (force falls off beyond a few mm, Sec. 2.5)
  saturation_length: 10.0e-3    # length of the saturating shape (m), assumption
  magnetic_coupling: false      # horizontal potential scales with the magnetic co-energy, assumption

reference:
  # Printed values that the model derives; used only for cross-checks.
  L1: 0.131          # Table 2.1 (derived: Q/X + L0 = 0.13074 H)
  k_x: 172.0         # Table 2.1 (derived: 2 k I^2/X^3)
  k_i: -1.63         # Table 2.1 (derived: -2 k I/X^2)
  k_v: 1.25          # Table 2.1 (derived: Q I/X^2)
  hall_k: [-119.6, 33.87, 338.7, 1.568]   # Table 3.3 k1..k4 as printed (k3 = 338.7 is an erratum for 33.87)
