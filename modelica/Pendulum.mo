within ;
model Pendulum "One of two spring-coupled inverted pendula (thesis Eqs. 6-19, 6-20)"
  // Pendulum n (n = 1: Eq. 6-19, n = 2: Eq. 6-20), with g = a(t)^2 / ((1 + dm) l^2):
  //   der(theta) = omega                                      + E(1) d
  //   der(omega) = theta - n g theta + n / (1 + dm) u + n g theta_other + E(2) d
  // i.e. A = [0 1; 1 0], W = [0 0; -n g 0] x, Z = [0 0; n g 0] x_other and the
  // input matrix [0; n] (1 - dm / (1 + dm)) = [0; n] / (1 + dm).
  //
  // Readings (thesis-readings.md):
  //  R6.1  The input acts on the second state, B = [0; 1] and [0; 2], as in
  //        Eqs. 6-19/6-20 (6-21/6-22 print [1; 0] and [2; 0]).
  //  R6.3  The 1 at position (1,2) of the W and z matrices of Eqs. 6-19 ... 6-22 is
  //        dropped: the only coupling is through the other pendulum's angle.
  // Eq. 6-20 prints d1(t) for the second pendulum too; each instance takes its
  // own disturbance input d (section 6.4 gives no d(t); it defaults to 0).
  // x(0) = [4; 0] for both pendula (Eqs. 6-21, 6-22).
  //
  // min/max: a/l in [0, 1] and |dm| < 0.1 are the thesis's bounds (section 6.4.1;
  // the second pendulum's tighter |dm2| < 0.05 is not expressible per index).
  parameter Integer n(min = 1, max = 2) = 1 "Pendulum index: input matrix [0; n], coupling n g";
  parameter Real dm(min = -0.1, max = 0.1) = 0 "Mass uncertainty Delta m_n";
  parameter Real a_l(min = 0, max = 1) = 0.5 "Spring attachment a/l";
  parameter Real E1(min = -10, max = 10) = 0.1 "Disturbance distribution E(1) (Eq. 6-19)";
  parameter Real E2(min = -10, max = 10) = 0.1 "Disturbance distribution E(2) (Eq. 6-19)";
  input Real u(start = 0) "Control input u_n";
  input Real theta_other(start = 0) "Angle of the other pendulum [rad]";
  input Real d(start = 0) "Disturbance d_n";
  output Real theta(start = 4) "Angle x_n1 = theta_n [rad]";
  output Real omega(start = 0) "Angular velocity x_n2 [rad/s]";
protected
  Real g "Spring term a^2 / ((1 + dm) l^2)";
equation
  g = a_l ^ 2 / (1 + dm);
  der(theta) = omega + E1 * d;
  der(omega) = theta - n * g * theta + n / (1 + dm) * u + n * g * theta_other + E2 * d;
end Pendulum;
