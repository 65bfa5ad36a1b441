// The read path behind GET /api/v1/patients?limit=50, piece by piece, on a real SQLite file of 10,000
// patients: the keyset query, the JSON serialisation, and the token lookup every request makes.
// Also the cost of one argon2id password hash (what a login spends). Run: build/bench/records_bench
#include <benchmark/benchmark.h>

#include <filesystem>

#include "api/representations.hpp"
#include "auth/secrets.hpp"
#include "cuffwatch/store/migrations.hpp"
#include "cuffwatch/store/patient_repository.hpp"
#include "cuffwatch/store/user_repository.hpp"

using namespace cuffwatch;

namespace {

struct Fixture {
  std::string path;
  std::unique_ptr<store::Connection> conn;
  std::string token_hash;
  Fixture() {
    path = (std::filesystem::temp_directory_path() / ("cw_bench_" + std::to_string(::getpid()) + ".sqlite3")).string();
    conn = std::make_unique<store::Connection>(store::DatabaseOptions{path, 1000, "normal"});
    store::apply_migrations(*conn);
    store::Transaction tx(*conn);
    store::UserRecord u{0, "bench", "Bench", "admin", "x", false, "2026-01-01T00:00:00.000Z", "2026-01-01T00:00:00.000Z"};
    u.id = store::UserRepository(*conn).insert(u);
    store::PatientRepository patients(*conn);
    for (int i = 0; i < 10000; ++i) {
      store::PatientRecord p;
      p.pseudonym = "P-" + std::to_string(100000 + i);
      p.name = "Synthetic Patient " + std::to_string(i);
      p.date_of_birth = "1960-01-01";
      p.sex = "unknown";
      p.affected_side = "right";
      p.notes = "Seeded for benchmarks.";
      p.created_at = p.updated_at = "2026-01-01T00:00:00.000Z";
      patients.insert(p);
    }
    server::auth::init_crypto();
    const std::string token = server::auth::new_token("cw_");
    token_hash = server::auth::token_hash(token);
    store::TokenRecord t{0, token_hash, "session", u.id, "admin", "", "2026-01-01T00:00:00.000Z", std::nullopt, std::nullopt};
    store::TokenRepository(*conn).insert(t);
    tx.commit();
  }
  ~Fixture() {
    conn.reset();
    for (const char* s : {"", "-wal", "-shm"}) std::filesystem::remove(path + s);
  }
};

Fixture& fixture() {
  static Fixture f;
  return f;
}

void BM_PatientPageQuery(benchmark::State& state) {
  auto& f = fixture();
  store::PatientRepository repo(*f.conn);
  store::PatientQuery q;
  q.limit = 50;
  for (auto _ : state) benchmark::DoNotOptimize(repo.list(q));
}
BENCHMARK(BM_PatientPageQuery)->Unit(benchmark::kMicrosecond);

void BM_PatientPageSerialise(benchmark::State& state) {
  auto& f = fixture();
  store::PatientQuery q;
  q.limit = 50;
  const auto page = store::PatientRepository(*f.conn).list(q);
  std::size_t bytes = 0;
  for (auto _ : state) {
    auto res = server::api::page_response(page.items, [](server::api::JsonWriter& w, const store::PatientRecord& p) { server::api::write(w, p); },
                                          std::optional<std::string>("cursor"));
    bytes = res.body().size();
    benchmark::DoNotOptimize(res);
  }
  state.counters["bytes"] = static_cast<double>(bytes);
}
BENCHMARK(BM_PatientPageSerialise)->Unit(benchmark::kMicrosecond);

void BM_TokenLookup(benchmark::State& state) {
  auto& f = fixture();
  store::TokenRepository tokens(*f.conn);
  store::UserRepository users(*f.conn);
  for (auto _ : state) {
    auto t = tokens.find_by_hash(f.token_hash);
    benchmark::DoNotOptimize(users.find(t->user_id));
  }
}
BENCHMARK(BM_TokenLookup)->Unit(benchmark::kMicrosecond);

void BM_PasswordHashArgon2id(benchmark::State& state) {
  server::auth::init_crypto();
  for (auto _ : state) benchmark::DoNotOptimize(server::auth::hash_password("a-password-of-some-length", {2, 64u << 20}));
}
BENCHMARK(BM_PasswordHashArgon2id)->Unit(benchmark::kMillisecond)->Iterations(10);

}  // namespace

BENCHMARK_MAIN();
