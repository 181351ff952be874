model PIMotor "DC motor under a PI speed controller inside the model: the gains are the knobs"
  parameter Real R(unit = "Ohm") = 1.0 "Armature resistance";
  parameter Real La(unit = "H") = 0.05 "Armature inductance";
  parameter Real K(unit = "N.m/A") = 0.1 "Torque and back-EMF constant";
  parameter Real J(unit = "kg.m2") = 0.01 "Rotor and load inertia";
  parameter Real bm(unit = "N.m.s/rad") = 0.01 "Viscous friction of the shaft";
  parameter Real omega_ref(unit = "rad/s") = 10 "Speed set-point";
  parameter Real Kp(unit = "V.s/rad") = 1.0 "Proportional gain";
  parameter Real Ki(unit = "V/rad") = 5.0 "Integral gain";
  output Real omega(unit = "rad/s", start = 0, fixed = true) "Shaft speed";
  output Real V(unit = "V") "Armature voltage the controller applies";
  Real i(unit = "A", start = 0, fixed = true) "Armature current";
  Real e_int(unit = "rad", start = 0, fixed = true) "Integral of the speed error";
equation
  der(e_int) = omega_ref - omega;
  V = Kp * (omega_ref - omega) + Ki * e_int;
  La * der(i) = V - R * i - K * omega;
  J * der(omega) = K * i - bm * omega;
end PIMotor;
