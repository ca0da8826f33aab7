within ;
model GeneratorElectrical "Single machine on an infinite bus, electrical subsystem (thesis Eqs. 5-59, 5-60, 5-62)"
  // States x11 = delta, x12 = S, x13 = lambda_fd, x14 = E_fq of Eq. 5-60, with the
  // coefficients of Table 5-1 computed from the Table 5-2 quantities below.
  //
  // Readings (thesis-readings.md):
  //  R5.1  Table 5-2 is kept as printed, although X'_d, X_d are negative and
  //        X_q = X'_q = 0; every entry is a parameter so a user can correct it.
  //        a31 uses X_d + X'_d as printed (the usual model has the difference).
  //        The printed table gives a21 = -4019.06, a22 = -2.16568, a23 = 15.685,
  //        c1 = 29.5858, a31 = 6.56478, a32 = -1.02355, a41 = -1.51602,
  //        a43 = 0.0029583, a44 = -0.5, k1 = 1.5.
  //  R5.2  a22 multiplies x12 (Eq. 5-59, position (2,2)), not x11 as the printed
  //        A1 of Eq. 5-62 has it.
  // The turbine subsystem (GeneratorTurbine) supplies x25 = T_m; this subsystem
  // supplies x11 and x12 to it. E1 d1 of Eq. 5-62 enters through the input d
  // (section 5.4 gives no d1(t); it defaults to 0). The measured outputs are
  // y = C1 x with the printed C1 as parameters.
  //
  // min/max: the boxes contain the printed (partly unphysical, R5.1) values and
  // exclude only zero or sign changes of the quantities that are divided by
  // (M, T'_do, tau_v); X_e + X'_d = 0 (a pole of a21, a23, a31, ...) lies inside
  // the reactance boxes and cannot be excluded by bounds.
  parameter Real e_o(min = 0, max = 2) = 1 "Infinite bus voltage e_o [p.u.] (Table 5-2)";
  parameter Real Xdp(min = -2, max = 2) = -0.176 "d-axis transient reactance X'_d [p.u.] (Table 5-2)";
  parameter Real Xqp(min = -2, max = 2) = 0 "q-axis transient reactance X'_q [p.u.] (Table 5-2)";
  parameter Real M(min = 1e-4, max = 100) = 0.0338 "Inertia constant M (Table 5-2)";
  parameter Real Xe(min = 0, max = 2) = 0.00186 "Line and transformer reactance X_e [p.u.] (Table 5-2)";
  parameter Real Kd(min = 0, max = 100) = 0.0732 "Damping coefficient K_d (Table 5-2)";
  parameter Real Tdop(min = 1e-3, max = 100) = 5.41588 "d-axis open-circuit time constant T'_do [s] (Table 5-2)";
  parameter Real Xd(min = -5, max = 5) = -0.96719 "d-axis synchronous reactance X_d [p.u.] (Table 5-2)";
  parameter Real kv(min = 0, max = 100) = 3 "Voltage regulator gain k_v (Table 5-2)";
  parameter Real tau_v(min = 1e-3, max = 100) = 2 "Voltage regulator time constant tau_v [s] (Table 5-2)";
  parameter Real E1(min = -10, max = 10) = 0.1 "Disturbance distribution, entry of E1 = E1*[1;1;1;1] (Eq. 5-62)";
  parameter Real C11(min = -10, max = 10) = 0.8 "Output matrix C1(1,1) (Eq. 5-62)";
  parameter Real C12(min = -10, max = 10) = 0.1 "Output matrix C1(1,2) (Eq. 5-62)";
  parameter Real C13(min = -10, max = 10) = 0 "Output matrix C1(1,3) (Eq. 5-62)";
  parameter Real C14(min = -10, max = 10) = 0 "Output matrix C1(1,4) (Eq. 5-62)";
  parameter Real C21(min = -10, max = 10) = 0 "Output matrix C1(2,1) (Eq. 5-62)";
  parameter Real C22(min = -10, max = 10) = 1 "Output matrix C1(2,2) (Eq. 5-62)";
  parameter Real C23(min = -10, max = 10) = 0 "Output matrix C1(2,3) (Eq. 5-62)";
  parameter Real C24(min = -10, max = 10) = 0.1 "Output matrix C1(2,4) (Eq. 5-62)";
  input Real u(start = 0) "Excitation command u1";
  input Real T_m(start = 0) "Mechanical power x25 of the turbine subsystem [p.u.]";
  input Real d(start = 0) "Disturbance d1";
  output Real delta(start = 0.7105) "Rotor angle x11 [rad]";
  output Real S(start = 0) "Speed deviation x12 [rad/s]";
  output Real lambda_fd(start = 5.604) "Field flux linkage x13";
  output Real E_fq(start = 0.8) "Excitation bus voltage x14";
  output Real y1 "Measured output y11 = C1(1,:) x1";
  output Real y2 "Measured output y12 = C1(2,:) x1";
protected
  Real a21 "Table 5-1";
  Real a22 "Table 5-1";
  Real a23 "Table 5-1";
  Real c1 "Table 5-1";
  Real a31 "Table 5-1";
  Real a32 "Table 5-1";
  Real a41 "Table 5-1";
  Real a43 "Table 5-1";
  Real a44 "Table 5-1";
  Real k1 "Table 5-1";
equation
  // Table 5-1 as printed
  a21 = -e_o ^ 2 * (Xdp - Xqp) / (4 * M * (Xe + Xqp) * (Xe + Xdp));
  a22 = -Kd / M;
  a23 = -e_o / (2 * M * Tdop * (Xe + Xdp));
  c1 = 1 / M;
  a31 = e_o * (Xd + Xdp) / (Xe + Xdp);
  a32 = -(Xe + Xd) / (Tdop * (Xe + Xdp));
  a41 = -kv * e_o * Xdp / (tau_v * (Xe + Xdp));
  a43 = -kv * Xe / (tau_v * Tdop * (Xe + Xdp));
  a44 = -1 / tau_v;
  k1 = kv / tau_v;
  // Eq. 5-60 (a22 at x12 per R5.2), plus E1 d1 of Eq. 5-62
  der(delta) = S + E1 * d;
  der(S) = a21 * sin(2 * delta) + a22 * S + a23 * lambda_fd * sin(delta) + c1 * T_m + E1 * d;
  der(lambda_fd) = a31 * cos(delta) + a32 * lambda_fd + E_fq + E1 * d;
  der(E_fq) = a41 * cos(delta) + a43 * lambda_fd + a44 * E_fq + k1 * u + E1 * d;
  y1 = C11 * delta + C12 * S + C13 * lambda_fd + C14 * E_fq;
  y2 = C21 * delta + C22 * S + C23 * lambda_fd + C24 * E_fq;
end GeneratorElectrical;
