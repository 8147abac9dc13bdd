#pragma once
/// @file channels.hpp
/// The channel names of the gap-stack contract (docs/CHANNELS.md). Use these constants,
/// never string literals, so that a rename is one edit.

namespace gap::channels {

inline constexpr const char* kArmState = "ARM_STATE";          ///< gap::arm_state_t, 1 kHz
inline constexpr const char* kArmCommand = "ARM_COMMAND";      ///< gap::arm_command_t, 1 kHz
inline constexpr const char* kCameraWrist = "CAMERA_WRIST";    ///< gap::image_t
inline constexpr const char* kCameraFront = "CAMERA_FRONT";    ///< gap::image_t
inline constexpr const char* kCameraStatus = "CAMERA_STATUS";  ///< gap::camera_status_t, ~1 Hz per camera
inline constexpr const char* kPolicyAction = "POLICY_ACTION";  ///< gap::action_chunk_t, 10 Hz
/// gap::action_chunk_t, 10 Hz: the scripted expert's clean chunk while it executes a
/// perturbed one on POLICY_ACTION (DART-style collection); the label of the dataset.
inline constexpr const char* kExpertAction = "EXPERT_ACTION";
inline constexpr const char* kPhase = "PHASE";                 ///< gap::phase_t, 10 Hz
inline constexpr const char* kServoStatus = "SERVO_STATUS";    ///< gap::servo_status_t, 10 Hz
inline constexpr const char* kInferStatus = "INFER_STATUS";    ///< gap::infer_status_t, 10 Hz
inline constexpr const char* kDriverStatus = "DRIVER_STATUS";  ///< gap::driver_status_t, 10 Hz
inline constexpr const char* kEpisode = "EPISODE";             ///< gap::episode_t, events
inline constexpr const char* kSimTask = "SIM_TASK";            ///< gap::sim_task_t, 10 Hz
inline constexpr const char* kExpertPhase = "EXPERT_PHASE";    ///< gap::expert_phase_t, 10 Hz
inline constexpr const char* kSimControl = "SIM_CONTROL";      ///< gap::sim_control_t, events
inline constexpr const char* kEstop = "ESTOP";                 ///< gap::estop_t, events
inline constexpr const char* kAuthStatus = "AUTH_STATUS";     ///< gap::auth_status_t, 1 Hz (docs/auth.md)

}  // namespace gap::channels
