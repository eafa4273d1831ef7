// Tolerances of the test suite, in one place (never inline in a test).
#pragma once

namespace nmpc::test {

/// Closed loops against the authors' CasADi runs, scaled by each column's largest magnitude
/// (issue 2: 1e-5; IPOPT's tolerance moves them by ~1e-7).
inline constexpr double kReferenceClosedLoop = 1e-5;
/// AD against central finite differences with step 1e-6 (first derivatives) or 1e-4 (second,
/// from differences of AD gradients), relative to max(1, |value|).
inline constexpr double kFiniteDifferenceFirst = 1e-6;
inline constexpr double kFiniteDifferenceSecond = 1e-6;
/// CSTR: distance to the setpoint at the last step, |x - xs| / |xs|.
inline constexpr double kCstrSetpoint = 1e-3;
/// CSTR: multiple shooting vs collocation, scaled by each column's largest magnitude.
inline constexpr double kCstrMethodsAgree = 1e-3;
/// A setpoint change (examples/cstr_setpoint_change.toml): distance to the new setpoint at the
/// last step, |x - xs_new| / |xs_new| (the runs end within 2e-6 of it, h still closing in).
inline constexpr double kSetpointChange = 1e-4;
/// Our SQP (or QP solver) against IPOPT over a closed loop, scaled by each column's largest magnitude.
inline constexpr double kSqpVsIpopt = 1e-6;
/// Our SQP's iterates against those recorded before the stage-block layer (the same arithmetic up
/// to summation order), relative to max(1, |value|).
inline constexpr double kStageBlockIterates = 1e-12;
/// Bounds respected by the applied inputs (IPOPT's bound relaxation is 1e-8 relative).
inline constexpr double kBoundViolation = 1e-7;

}  // namespace nmpc::test
