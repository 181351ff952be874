model MassSpringDamper "A mass on a spring and a damper, pushed by a force"
  parameter Real m(unit = "kg") = 1.0 "Mass";
  parameter Real c(unit = "N.s/m") = 0.5 "Damping";
  parameter Real k(unit = "N/m") = 4.0 "Stiffness";
  parameter Real x0(unit = "m") = 0 "Initial position";
  parameter Real v0(unit = "m/s") = 0 "Initial velocity";
  input Real F(unit = "N", start = 0) "Applied force";
  output Real x(unit = "m", start = x0, fixed = true) "Position";
  Real v(unit = "m/s", start = v0, fixed = true) "Velocity";
equation
  der(x) = v;
  m * der(v) = F - c * v - k * x;
end MassSpringDamper;
