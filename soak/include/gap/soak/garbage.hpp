#pragma once
/// @file garbage.hpp
/// Hostile messages for gap-soak's floods: every one is a message the stack's contract says its
/// receivers must drop (undecodable bytes, wrong sizes, NaN / Inf / 1e300 where the contract
/// rejects them, stale timestamps), never a well-formed in-contract message: those are obeyed by
/// design (stopping them is what authenticated channels are for), and would move the arm.

#include <gap/action_chunk_t.hpp>
#include <gap/arm_command_t.hpp>
#include <gap/arm_state_t.hpp>
#include <gap/sim_task_t.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "gap/soak/schedule.hpp"

namespace gap::soak {

/// The newest real messages, the base of the decodable variants (a flood before any arrived
/// uses plausible defaults).
struct Templates {
  gap::arm_state_t state{};
  gap::arm_command_t command{};
  gap::action_chunk_t chunk{};
  gap::sim_task_t task{};
  bool have_state = false, have_command = false, have_chunk = false, have_task = false;
};

/// The channels a flood picks from.
std::vector<std::string> flood_channels();

struct Garbage {
  std::string channel;
  std::string kind;  ///< random_bytes | truncated | wrong_size | nan | inf | huge | stale
  std::vector<uint8_t> bytes;
};

/// One hostile message on a channel drawn from flood_channels().
Garbage make_garbage(Rng& rng, const Templates& templates);

}  // namespace gap::soak
