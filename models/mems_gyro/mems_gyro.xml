<!--
  z-axis MEMS vibratory gyroscope, Fei, Juan & Li (2011), eq. 2 in its
  non-dimensional form (divided by m, q0 and w0^2):

    x_dd + dxx x_d + dxy y_d + wx^2 x + wxy y = ux + 2 Omega_z y_d
    y_dd + dxy x_d + dyy y_d + wxy x + wy^2 y = uy - 2 Omega_z x_d

  i.e.  q_dd + (D + 2 Omega) q_d + Kb q = u,
        D  = [[dxx, dxy], [dxy, dyy]],   Kb = [[wx^2, wxy], [wxy, wy^2]],
        Omega = [[0, -Omega_z], [Omega_z, 0]].

  Nominal values (docs/papers.md#gyroscope-parameters): wx^2 = 355.3, wy^2 = 532.9,
  wxy = 70.99, dxx = dyy = 0.01, dxy = 0.002, Omega_z = 0.1.

  Mass.  One proof-mass body of unit mass on two slide joints "x" and "y"
  (world axes), so the joint-space mass matrix is exactly the identity I2.
  Contacts and gravity are off: nothing but the terms of eq. 2 acts.

  Diagonal terms.  MuJoCo joint stiffness/damping are diagonal.  The coupling
  is carried by a fixed tendon L+ = x + y.  A tendon spring/damper of
  stiffness k and damping c adds k J^T J and c J^T J to the joint-space
  stiffness/damping, with J = [1, 1]:  J^T J = [[1, 1], [1, 1]].  So

      tendon "couple_plus":  stiffness = wxy,   damping = dxy    (off-diagonal)
      joint x:               stiffness = wx^2 - wxy = 355.3 - 70.99 = 284.31
                             damping   = dxx - dxy  = 0.01  - 0.002 = 0.008
      joint y:               stiffness = wy^2 - wxy = 532.9 - 70.99 = 461.91
                             damping   = dyy - dxy  = 0.01  - 0.002 = 0.008

  and the totals are exactly Kb and D.  A second tendon "couple_minus"
  L- = x - y (J^T J = [[1, -1], [-1, 1]]) carries a negative coupling: in
  general tendon+ = max(c, 0), tendon- = max(-c, 0) and each joint carries
  its diagonal term minus |c|.  comet_sim/plants/gyro.py (apply_params) sets all of these at run
  time from the (possibly varied) parameters with exactly this rule; the
  values written here are the nominal ones so that the file on its own is
  the nominal plant.  Spring reference lengths are zero (q = 0 at rest).

  Coriolis.  2 Omega_z (y_d, -x_d) is a skew-symmetric velocity coupling that
  no passive MuJoCo element (all symmetric) can represent.  It enters as an
  equivalent applied generalised force: comet_sim/sim/gyro.py writes
  qfrc_applied = 2 Omega_z [y_d, -x_d] before every physics step (evaluated
  at the step's mid-point velocity estimate, see sim/gyro.py).  No rotating frame
  is used, so no centrifugal term Omega_z^2 q appears and eq. 2 (which
  neglects it) holds exactly.  (For scale: a really rotating frame would add
  Omega_z^2 q = 0.01 q, i.e. 2.8e-5 of wx^2 and 1.9e-5 of wy^2.)  Omega_z is
  recorded below as the custom numeric "Omega_z", equal to the runtime's PlantParams.omega_z (tests/test_mems.py).

  Control.  ux and uy enter through two unlimited motor actuators, gear 1,
  on the joints x and y (force = ctrl).

  Integrator: RK4.  The default timestep 2.5e-4 is justified by the timestep-halving
  convergence test in tests/test_mems_targets.py (the runtime may override it).
-->
<mujoco model="mems_gyro">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.00025" integrator="RK4" gravity="0 0 0">
    <flag contact="disable"/>
  </option>

  <custom>
    <numeric name="Omega_z" data="0.1"/>
  </custom>

  <worldbody>
    <body name="proof_mass">
      <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>
      <joint name="x" type="slide" axis="1 0 0" stiffness="284.31" damping="0.008" springref="0"/>
      <joint name="y" type="slide" axis="0 1 0" stiffness="461.91" damping="0.008" springref="0"/>
      <geom name="mass" type="box" size="0.1 0.1 0.02" contype="0" conaffinity="0" rgba="0.8 0.6 0.2 1"/>
    </body>
  </worldbody>

  <tendon>
    <fixed name="couple_plus" stiffness="70.99" damping="0.002" springlength="0">
      <joint joint="x" coef="1"/>
      <joint joint="y" coef="1"/>
    </fixed>
    <fixed name="couple_minus" stiffness="0" damping="0" springlength="0">
      <joint joint="x" coef="1"/>
      <joint joint="y" coef="-1"/>
    </fixed>
  </tendon>

  <actuator>
    <motor name="ux" joint="x" gear="1"/>
    <motor name="uy" joint="y" gear="1"/>
  </actuator>
</mujoco>
