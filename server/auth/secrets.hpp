// Password hashing (argon2id, memory-hard, libsodium) and opaque bearer tokens: random secrets shown to
// their owner once, of which only a hash is kept.
#pragma once

#include <string>
#include <string_view>

namespace cuffwatch::server::auth {

struct KdfLimits {
  unsigned long long ops = 2;
  std::size_t mem_bytes = 64u << 20;
};

// Call once before any other function here (thread-safe, idempotent).
void init_crypto();

std::string hash_password(std::string_view password, const KdfLimits& limits);
// Constant-time verification against libsodium's encoded hash; false for a malformed hash.
bool verify_password(const std::string& encoded_hash, std::string_view password);

// "<prefix><43 chars of base64url>" from 32 random bytes.
std::string new_token(std::string_view prefix);
// Hex BLAKE2b-256 of the token: what the database stores and looks up.
std::string token_hash(std::string_view token);

// A random password for the first admin account (24 chars of base64url).
std::string random_password();

}  // namespace cuffwatch::server::auth
