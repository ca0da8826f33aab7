within ;
model Benchmark "One 2-state subsystem of the three-subsystem benchmark (thesis sections 4.4 and 7.4, Eq. 4-1)"
  // Eq. 4-1 (Eq. 7-1 in section 7.4) without the fault term (faults act on u):
  //   der(x) = A x + B u + Z + W(x, t) + E d(t),   y = C x = x (C = I),
  //   Z = Ga x_a + Gb x_b,                            (interconnection z_i)
  //   W = [0; (W1s sin(t) + W1c cos(2 t)) x1 + (W2s sin(t) + W2c cos(2 t)) x2],
  //   d(t) = d0 + d_amp sin(d_omega t).
  // x_a, x_b are the states of the two other subsystems in the printed order:
  // subsystem 1 takes x2 (a) and x3 (b), subsystem 2 x1 (a) and x3 (b),
  // subsystem 3 x1 (a) and x2 (b).
  //
  // One parameterised model for the six printed subsystems: they share this
  // structure and differ only in numbers, so the physics is written (and
  // validated) once. The defaults are section 4.4, subsystem 1; the other five
  // parameter sets (including the initial states, the start values of x1, x2)
  // are in Benchmark.sets.toml, transcribed from sections 4.4 and 7.4:
  //
  //   set  A                 Ga (x_a)        Gb (x_b)          W1s W1c W2s W2c x(0)
  //   4.1  [0 -6;  6  1]     [0 0; 1 1]      [0 0;  1  1]      0   4   -2  0   [0.4; -0.1]
  //   4.2  [0 -1; -2 -7]     [0 0; 1 2]      [0 0;  1  2]      2   0   0   4   [0.3; -0.2]
  //   4.3  [0 -1; -4 -5]     [0 0; 2 1]      [0 0; -2 -1]      6   0   0   2   [-0.3; -0.3]
  //   7.1  [0  1; -2  3]     as 4.1                            as 4.1          [0.4; 0.1]
  //   7.2  [0  1;  2  2]     as 4.2                            as 4.2          [0.3; -0.2]
  //   7.3  [0  1; -4  5]     as 4.3                            as 4.3          [-0.3; -0.3]
  //   all: B = [0; 1], E = [0.1; 0.3], d(t) = 0.3 + 0.01 sin(100 t).
  //
  // Reading: section 7.4 prints E_i but no d_i(t), while its discussion of
  // Fig. 7-12 attributes the estimation error to "the disturbance and
  // interactions"; the section 7.4 sets use the d(t) of section 4.4 (set
  // d0 = d_amp = 0 for none).
  //
  // min/max: the thesis gives no bounds for this numerical example; the boxes
  // (|coefficient| <= 100, |d| <= 10, 0 <= d_omega <= 1e4) are sanity bounds
  // that contain every printed value.
  parameter Real A11(min = -100, max = 100) = 0 "A(1,1)";
  parameter Real A12(min = -100, max = 100) = -6 "A(1,2)";
  parameter Real A21(min = -100, max = 100) = 6 "A(2,1)";
  parameter Real A22(min = -100, max = 100) = 1 "A(2,2)";
  parameter Real B1(min = -100, max = 100) = 0 "B(1)";
  parameter Real B2(min = -100, max = 100) = 1 "B(2)";
  parameter Real E1(min = -100, max = 100) = 0.1 "E(1)";
  parameter Real E2(min = -100, max = 100) = 0.3 "E(2)";
  parameter Real Ga11(min = -100, max = 100) = 0 "Interconnection from x_a, (1,1)";
  parameter Real Ga12(min = -100, max = 100) = 0 "Interconnection from x_a, (1,2)";
  parameter Real Ga21(min = -100, max = 100) = 1 "Interconnection from x_a, (2,1)";
  parameter Real Ga22(min = -100, max = 100) = 1 "Interconnection from x_a, (2,2)";
  parameter Real Gb11(min = -100, max = 100) = 0 "Interconnection from x_b, (1,1)";
  parameter Real Gb12(min = -100, max = 100) = 0 "Interconnection from x_b, (1,2)";
  parameter Real Gb21(min = -100, max = 100) = 1 "Interconnection from x_b, (2,1)";
  parameter Real Gb22(min = -100, max = 100) = 1 "Interconnection from x_b, (2,2)";
  parameter Real W1s(min = -100, max = 100) = 0 "Uncertainty W(2): coefficient of sin(t) x1";
  parameter Real W1c(min = -100, max = 100) = 4 "Uncertainty W(2): coefficient of cos(2t) x1";
  parameter Real W2s(min = -100, max = 100) = -2 "Uncertainty W(2): coefficient of sin(t) x2";
  parameter Real W2c(min = -100, max = 100) = 0 "Uncertainty W(2): coefficient of cos(2t) x2";
  parameter Real d0(min = -10, max = 10) = 0.3 "Disturbance d(t): constant part";
  parameter Real d_amp(min = -10, max = 10) = 0.01 "Disturbance d(t): amplitude of the sine";
  parameter Real d_omega(min = 0, max = 1e4) = 100 "Disturbance d(t): angular frequency of the sine [rad/s]";
  input Real u(start = 0) "Control input u_i";
  input Real xa1(start = 0) "State 1 of the first other subsystem";
  input Real xa2(start = 0) "State 2 of the first other subsystem";
  input Real xb1(start = 0) "State 1 of the second other subsystem";
  input Real xb2(start = 0) "State 2 of the second other subsystem";
  output Real x1(start = 0.4) "State x_i1";
  output Real x2(start = -0.1) "State x_i2";
  output Real dist "Disturbance d_i(t)";
protected
  Real w "Matched uncertainty W(2)";
equation
  dist = d0 + d_amp * sin(d_omega * time);
  w = (W1s * sin(time) + W1c * cos(2 * time)) * x1 + (W2s * sin(time) + W2c * cos(2 * time)) * x2;
  der(x1) = A11 * x1 + A12 * x2 + B1 * u + Ga11 * xa1 + Ga12 * xa2 + Gb11 * xb1 + Gb12 * xb2 + E1 * dist;
  der(x2) = A21 * x1 + A22 * x2 + B2 * u + Ga21 * xa1 + Ga22 * xa2 + Gb21 * xb1 + Gb22 * xb2 + w + E2 * dist;
end Benchmark;
