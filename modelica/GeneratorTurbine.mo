within ;
model GeneratorTurbine "Single machine on an infinite bus, turbine subsystem (thesis Eqs. 5-59, 5-61, 5-63)"
  // States x25 = T_m, x26 = lambda_fq of Eq. 5-61, with the coefficients of
  // Table 5-1 computed from the Table 5-2 quantities below.
  //
  // Readings (thesis-readings.md):
  //  R5.1  Table 5-2 is kept as printed (X_q = X'_q = 0, T'_qo < 0), so a61 = 0
  //        and a65 = a66 = 2.0404 (a65 and a66 share one formula in Table 5-1);
  //        a52 = -1.02, a55 = -5, k2 = 5. Every entry is a parameter.
  //  R5.2  The interconnection z2 of Eq. 5-63 multiplies a52 by x11; Eq. 5-59
  //        multiplies it by x2 = S (= x12). Eq. 5-59 is used: z2 = [a52 x12;
  //        a61 sin x11], so this subsystem takes S and delta from the electrical
  //        subsystem (GeneratorElectrical).
  // E2 d2 of Eq. 5-63 enters through the input d (section 5.4 gives no d2(t); it
  // defaults to 0). The measured output is y = C2 x, C2 = [0 1] as printed.
  //
  // min/max: the boxes contain the printed values; X_e + X'_q = 0 and T'_qo = 0
  // (poles of a61, a65) lie inside them and cannot be excluded by bounds.
  parameter Real e_o(min = 0, max = 2) = 1 "Infinite bus voltage e_o [p.u.] (Table 5-2)";
  parameter Real Xqp(min = -2, max = 2) = 0 "q-axis transient reactance X'_q [p.u.] (Table 5-2)";
  parameter Real Xe(min = 0, max = 2) = 0.00186 "Line and transformer reactance X_e [p.u.] (Table 5-2)";
  parameter Real Tqop(min = -100, max = 100) = -0.4901 "q-axis open-circuit time constant T'_qo [s] (Table 5-2)";
  parameter Real Xq(min = -5, max = 5) = 0 "q-axis synchronous reactance X_q [p.u.] (Table 5-2)";
  parameter Real km(min = 0, max = 100) = 0.204 "Governor and turbine loop gain k_m (Table 5-2)";
  parameter Real tau_m(min = 1e-3, max = 100) = 0.2 "Governor and turbine loop time constant tau_m [s] (Table 5-2)";
  parameter Real E2(min = -10, max = 10) = 0.1 "Disturbance distribution, entry of E2 = E2*[1;1] (Eq. 5-63)";
  parameter Real C21(min = -10, max = 10) = 0 "Output matrix C2(1,1) (Eq. 5-63)";
  parameter Real C22(min = -10, max = 10) = 1 "Output matrix C2(1,2) (Eq. 5-63)";
  input Real u(start = 0) "Steam valve command u2";
  input Real S(start = 0) "Speed deviation x12 of the electrical subsystem [rad/s]";
  input Real delta(start = 0) "Rotor angle x11 of the electrical subsystem [rad]";
  input Real d(start = 0) "Disturbance d2";
  output Real T_m(start = 0.8) "Mechanical power x25 [p.u.]";
  output Real lambda_fq(start = 2.645) "Flux linkage x26";
  output Real y "Measured output y2 = C2 x2";
protected
  Real a52 "Table 5-1";
  Real a55 "Table 5-1";
  Real k2 "Table 5-1";
  Real a61 "Table 5-1";
  Real a65 "Table 5-1";
  Real a66 "Table 5-1";
equation
  // Table 5-1 as printed
  a52 = -km / tau_m;
  a55 = -1 / tau_m;
  k2 = 1 / tau_m;
  a61 = -e_o * (Xq + Xqp) / (Xe + Xqp);
  a65 = -(Xe + Xq) / (Tqop * (Xe + Xqp));
  a66 = -(Xe + Xq) / (Tqop * (Xe + Xqp));
  // Eq. 5-61 (z2 from Eq. 5-59 per R5.2), plus E2 d2 of Eq. 5-63
  der(T_m) = a52 * S + a55 * T_m + k2 * u + E2 * d;
  der(lambda_fq) = a61 * sin(delta) + a65 * T_m + a66 * lambda_fq + E2 * d;
  y = C21 * T_m + C22 * lambda_fq;
end GeneratorTurbine;
