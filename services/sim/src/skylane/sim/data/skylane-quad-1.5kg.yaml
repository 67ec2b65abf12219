# Skylane's 1.5 kg quadrotor: the 3DR Iris class (550 mm frame, 10-inch props, 4 x 920-950 kV motors),
# parameterised from the PX4 SITL Gazebo "iris" model (PX4-SITL_gazebo-classic, models/iris/iris.sdf)
# where it publishes a value, and derived (formula given) where it does not. See docs/physics.md.
name: skylane-quad-1.5kg
# iris.sdf base_link <mass>1.5</mass> (the paper's M_u = 1.5 kg).
mass_kg: 1.5
# iris.sdf rotor joints at (x, y) = (+-0.13, +-0.22) m -> centre-to-rotor sqrt(0.13^2 + 0.22^2) = 0.2555 m.
# Skylane uses the paper's symmetric X with the same radius (moment arm L/sqrt(2) = 0.181 m).
arm_length_m: 0.2555
# iris.sdf base_link inertia ixx = iyy = 0.029125, izz = 0.055225 kg m^2.
inertia_kgm2: [0.029125, 0.029125, 0.055225]
# iris.sdf motorConstant 5.84e-06 N/(rad/s)^2 x (2*pi/60)^2 = 6.4042e-08 N/RPM^2.
kf_n_per_rpm2: 6.4042e-08
# iris.sdf momentConstant 0.06 m (yaw moment / thrust) x kF = 3.8425e-09 N m/RPM^2.
km_nm_per_rpm2: 3.8425e-09
# 10-inch propeller (iris.sdf rotor collision cylinder radius 0.128 m).
prop_radius_m: 0.128
# ESC idle (~10 % of full speed); below it the motor stalls. Iris class ESCs idle around 1000 RPM.
rpm_min: 1000.0
# iris.sdf maxRotVelocity 1100 rad/s = 10504 RPM -> max thrust 4 x kF x Pmax^2 = 28.3 N, thrust-to-weight 1.92.
rpm_max: 10504.0
# Linear (rotor) drag D = diag(dx, dy, dz) in body axes, N s/m. Scaled from the Crazyflie identification
# (Forster 2015: 9.1785e-7 / 10.311e-7 kg/rad x sum of rotor speeds = 0.206 / 0.232 1/s mass-normalised at
# hover) by the rotor-drag law H ~ T * v / (Omega R): Crazyflie tip speed 35.0 m/s vs 101.6 m/s here ->
# x 0.345 -> 0.071 / 0.080 1/s -> x 1.5 kg. (Gazebo's rotorDragCoefficient is a tuning value; see docs.)
drag_coeff_n_s_per_m: [0.107, 0.107, 0.120]
# Dimensionless k_G of Shi et al. 2019 as fitted in gym-pybullet-drones (cf2x.urdf gnd_eff_coeff).
ground_effect_coeff: 11.36859
# G_k <= 1.0 x F_k: keeps (r_P / 4h)^2 finite at touchdown; it only binds within ~0.25 m of the ground.
ground_effect_max_gain: 1.0
# Collision box: rotors at +-0.181 m (x, y) plus the 0.128 m propeller radius; frame + battery 0.12 m tall.
body_half_extents_m: [0.31, 0.31, 0.06]
gravity_mps2: 9.81
# Yaw-moment sign per rotor, the paper's tau_z = sum (-1)^(k+1) M_k.
rotor_spin: [1.0, -1.0, 1.0, -1.0]
