// The commands that talk to waymarkd (--server ADDR): stream, upload,
// export, watch. They read scan folders with io::ScanSequence, like the
// in-process commands, and print the JSON of CLI.md.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "args.hpp"
#include "cloud/imu_file.hpp"
#include "cloud/sequence.hpp"
#include "commands.hpp"
#include "common/error.hpp"
#include "eval/trajectory.hpp"
#include "output.hpp"
#include "remote_options.hpp"
#include "waymark_client.hpp"

namespace waymark::cli {

void add_server_options(ArgParser& parser) {
  parser
      .option("server",
              "waymarkd's address, host:port (stream: replicas' addresses, comma-separated)")
      .option("key", "API key (default: the WAYMARK_KEY environment variable)")
      .option("tls-ca", "the server's CA certificate (PEM): speak TLS")
      .option("tls-cert", "client certificate (PEM), for mutual TLS")
      .option("tls-key", "client certificate's key (PEM)")
      .flag("json", "print one JSON object on stdout");
}

client::ClientOptions client_options(const ArgParser& parser) {
  client::ClientOptions options;
  options.address = parser.require("server");
  if (const auto key = parser.get("key")) {
    options.key = *key;
  } else if (const char* env = std::getenv("WAYMARK_KEY")) {
    options.key = env;
  }
  if (options.key.empty()) throw UsageError("no API key: give --key or set WAYMARK_KEY");
  options.tls_ca = parser.get("tls-ca").value_or("");
  options.tls_cert = parser.get("tls-cert").value_or("");
  options.tls_key = parser.get("tls-key").value_or("");
  if (options.tls_cert.empty() != options.tls_key.empty()) {
    throw UsageError("--tls-cert and --tls-key go together");
  }
  return options;
}

namespace {

using Clock = std::chrono::steady_clock;
namespace pb = ::waymark::v1;

double percentile(std::vector<double> values, double q) {
  if (values.empty()) return 0.0;
  std::sort(values.begin(), values.end());
  const double rank = q * static_cast<double>(values.size() - 1);
  const std::size_t lo = static_cast<std::size_t>(rank);
  const std::size_t hi = std::min(lo + 1, values.size() - 1);
  return values[lo] + (values[hi] - values[lo]) * (rank - static_cast<double>(lo));
}

double seconds(Clock::duration d) {
  return std::chrono::duration<double>(d).count();
}

PointCloud read_scan(const io::ScanSequence& sequence, std::size_t i) {
  io::SequenceScan scan = sequence.read(i);
  if (!scan.warning.empty()) std::cerr << "warning: " << scan.warning << "\n";
  return std::move(scan.cloud);
}

// The addresses of --server: one, or several separated by commas (replicas
// of one service, tried in turn when one fails).
std::vector<std::string> server_addresses(const ArgParser& parser) {
  std::vector<std::string> out;
  const std::string text = parser.require("server");
  std::size_t from = 0;
  while (from <= text.size()) {
    const std::size_t comma = std::min(text.find(',', from), text.size());
    if (comma > from) out.push_back(text.substr(from, comma - from));
    from = comma + 1;
  }
  if (out.empty()) throw UsageError("--server names no address");
  return out;
}

// Failures after which the stream goes on at another replica (or the same
// one again): the server is gone or going, or has not yet seen the old call end.
bool worth_failing_over(grpc::StatusCode code) {
  switch (code) {
    case grpc::StatusCode::UNAVAILABLE:
    case grpc::StatusCode::DEADLINE_EXCEEDED:
    case grpc::StatusCode::CANCELLED:
    case grpc::StatusCode::ABORTED:
    case grpc::StatusCode::UNKNOWN:
    case grpc::StatusCode::INTERNAL:
    case grpc::StatusCode::FAILED_PRECONDITION:  // the old call still holds the session
      return true;
    default:
      return false;
  }
}

// What the stream command has acknowledged so far, over all its attempts.
struct StreamTally {
  std::vector<double> latency_ms;
  std::map<std::int64_t, Eigen::Isometry3d> poses;  // by sequence: a resent scan counts once
  std::set<std::int64_t> durable;
  double behind_max = 0.0;
  std::size_t sent = 0;
  std::size_t refused = 0;      // scans the server refused (bad content, over its rate)
  std::size_t imu_frames = 0;   // acks whose odometry used the IMU's prediction
  std::size_t imu_flagged = 0;  // acks whose IMU samples were bad as data (LiDAR alone)
};

// An IMU's samples (--imu FILE) handed out scan by scan: scan i gets those
// stamped in [T(i-1), T(i)), T the scan's time on the IMU's clock, as the
// odometry takes them (odometry/imu_odometry.hpp); the first scan sent gets
// the last second before it.
class ImuFeed {
 public:
  ImuFeed(std::vector<io::ImuSample> samples, const io::ImuCalib& calib)
      : samples_(std::move(samples)), calib_(calib) {}
  const io::ImuCalib& calib() const { return calib_; }
  std::vector<io::ImuSample> between(std::optional<double> previous_scan, double scan) const {
    const double to = scan + calib_.time_offset_s;
    const double from = previous_scan ? *previous_scan + calib_.time_offset_s : to - 1.0;
    const auto before = [](const io::ImuSample& s, double t) { return s.t < t; };
    const auto first = std::lower_bound(samples_.begin(), samples_.end(), from, before);
    const auto last = std::lower_bound(first, samples_.end(), to, before);
    return {first, last};
  }

 private:
  std::vector<io::ImuSample> samples_;  // as in the file: stamps rising
  io::ImuCalib calib_;
};

// The scan's extras: its IMU samples since `previous_time` (the scan sent
// before it in this call; none for the call's first).
client::RemoteScanExtras extras_for(const ImuFeed* imu, const PointCloud& scan,
                                    std::optional<double>& previous_time) {
  client::RemoteScanExtras extras;
  if (imu) extras.imu = imu->between(previous_time, scan.timestamp);
  previous_time = scan.timestamp;
  return extras;
}

// One StreamScans call from the session's next sequence to `end`; returns
// when every scan is acknowledged, throws ClientError when the call fails.
// Cancels a call that has scans in flight and no acknowledgement for
// `stall_s` (a server that stopped without closing its connection: a paused
// replica); 0 never does.
class StallWatch {
 public:
  StallWatch(client::RemoteSession& session, double stall_s) : session_(session) {
    if (stall_s > 0.0) thread_ = std::thread([this, stall_s] { watch(stall_s); });
  }
  ~StallWatch() {
    {
      const std::lock_guard lock(mutex_);
      done_ = true;
    }
    wake_.notify_all();
    if (thread_.joinable()) thread_.join();
  }
  StallWatch(const StallWatch&) = delete;
  StallWatch& operator=(const StallWatch&) = delete;

  void sent() { change(+1); }
  void acked() { change(-1); }
  bool stalled() const { return stalled_.load(); }

 private:
  // The clock runs from the last ack, or from the send that ended a time
  // with nothing in flight.
  void change(int delta) {
    const std::lock_guard lock(mutex_);
    if (delta < 0 || in_flight_ == 0) last_ack_or_idle_ = Clock::now();
    in_flight_ += delta;
  }
  void watch(double stall_s) {
    const auto limit =
        std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(stall_s));
    std::unique_lock lock(mutex_);
    while (!wake_.wait_for(lock, std::chrono::milliseconds(100), [&] { return done_; })) {
      if (in_flight_ > 0 && Clock::now() - last_ack_or_idle_ > limit) {
        stalled_ = true;
        session_.cancel();
        return;
      }
    }
  }

  client::RemoteSession& session_;
  std::mutex mutex_;
  std::condition_variable wake_;
  long in_flight_ = 0;
  Clock::time_point last_ack_or_idle_ = Clock::now();
  bool done_ = false;
  std::atomic<bool> stalled_{false};
  std::thread thread_;
};

void stream_once(client::RemoteSession& session, const io::ScanSequence& sequence, std::size_t end,
                 double rate, std::size_t schedule_first, Clock::time_point t0, StreamTally& tally,
                 double stall_s, const ImuFeed* imu) {
  const std::size_t first = static_cast<std::size_t>(session.next_sequence());
  // A resumed call's first samples follow the last scan the session holds.
  std::optional<double> previous_time;
  if (imu && first > 0 && first <= sequence.size()) {
    previous_time = read_scan(sequence, first - 1).timestamp;
  }
  const auto record = [&](const client::RemoteScanResult& r, double latency_ms) {
    tally.latency_ms.push_back(latency_ms);
    // A refused scan has no sequence or pose: it counts as refused, not acknowledged.
    if (!r.refused) tally.poses[r.sequence] = r.pose_map;
    if (r.durable || r.duplicate) tally.durable.insert(r.sequence);
    if (r.refused) ++tally.refused;
    if (r.imu_used()) ++tally.imu_frames;
    if (!r.imu_problem.empty()) ++tally.imu_flagged;
    if (!r.error.empty()) std::cerr << "scan " << r.sequence << ": " << r.error << "\n";
  };
  const double limit = session.info().max_scans_per_second();
  if (rate <= 0.0) {
    // Lockstep: the next scan goes when the last one is acknowledged, and no
    // sooner than the server's per-session rate allows (so none is refused).
    const auto spacing = std::chrono::duration_cast<Clock::duration>(
        std::chrono::duration<double>(limit > 0.0 ? 1.0 / limit : 0.0));
    Clock::time_point last_send = Clock::now() - spacing;
    for (std::size_t i = first; i < end; ++i) {
      const PointCloud scan = read_scan(sequence, i);
      std::this_thread::sleep_until(last_send + spacing);
      const Clock::time_point send = Clock::now();
      last_send = send;
      const client::RemoteScanResult r =
          session.add_scan(scan, extras_for(imu, scan, previous_time));
      ++tally.sent;
      record(r, seconds(Clock::now() - send) * 1000.0);
    }
    session.close();
    return;
  }
  if (limit > 0.0 && rate > limit) {
    std::cerr << "stream: --rate " << rate << " is above the server's limit of " << limit
              << " scans a second per session: the scans beyond it are refused\n";
  }
  // A sensor's schedule: scan k goes at t0 + k / rate (or as soon as flow
  // control lets it); acknowledgements are read on this thread.
  std::mutex mutex;
  std::vector<Clock::time_point> sent_at(end - first), due_at(end - first);
  std::exception_ptr send_failure;
  StallWatch watch(session, stall_s);
  std::thread sender([&] {
    try {
      for (std::size_t i = first; i < end; ++i) {
        const PointCloud scan = read_scan(sequence, i);
        const Clock::time_point due =
            t0 + std::chrono::duration_cast<Clock::duration>(
                     std::chrono::duration<double>(static_cast<double>(i - schedule_first) / rate));
        std::this_thread::sleep_until(due);
        {
          const std::lock_guard lock(mutex);
          due_at[i - first] = due;
          sent_at[i - first] = Clock::now();
        }
        watch.sent();
        session.send(scan, extras_for(imu, scan, previous_time));
      }
    } catch (...) {
      send_failure = std::current_exception();
    }
  });
  std::size_t k = 0;
  while (k < end - first) {
    std::optional<client::RemoteScanResult> r = session.next_ack();
    if (!r) break;
    const Clock::time_point ack = Clock::now();
    double latency = 0.0;
    {
      const std::lock_guard lock(mutex);
      latency = seconds(ack - sent_at[k]) * 1000.0;
      tally.behind_max = std::max(tally.behind_max, seconds(ack - due_at[k]));
    }
    ++k;
    watch.acked();
    record(*r, latency);
  }
  sender.join();
  tally.sent += end - first;
  if (watch.stalled()) {
    throw client::ClientError(grpc::Status(grpc::StatusCode::UNAVAILABLE,
                                           "no acknowledgement for " + std::to_string(stall_s) +
                                               " s with scans in flight: the server is stalled"));
  }
  if (send_failure) std::rethrow_exception(send_failure);
  if (k < end - first) {
    session.close();  // throws the call's status when it failed
    throw client::ClientError(
        grpc::Status(grpc::StatusCode::UNAVAILABLE, "the stream ended before every ack"));
  }
  session.close();
}

int run_stream(const Args& args) {
  ArgParser parser("stream",
                   "--server ADDR[,ADDR...] --map NAME INPUT [--profile P] [--rate HZ]"
                   " [--segment P] [--imu FILE] [--json]");
  add_server_options(parser);
  parser.option("map", "the map (created when new)")
      .option("session", "session name (default: the input folder's name)")
      .choice("profile", "odometry profile: spinning or solid-state", std::string("spinning"),
              {"spinning", "solid-state"})
      .number("rate",
              "send this many scans a second, as a sensor would (default: as fast as"
              " acknowledged)",
              std::nullopt, 0.01, 1000)
      .integer("max-scans", "send at most this many scans", std::nullopt, 1, 1000000000)
      .number("stall-s",
              "with --rate: a call with scans in flight and no acknowledgement for this long is"
              " given up (a paused server) and goes on at the next --server address (default:"
              " never)",
              std::nullopt, 0.1, 3600)
      .number("failover-s",
              "with several --server addresses: give up after this long without reaching one",
              std::string("30"), 0.1, 3600)
      .option("poses", "write the acknowledged poses (T_map_sensor) here, KITTI layout")
      .choice("segment",
              "the server labels every keyframe (this segmentation profile): tiles and exports"
              " carry LAS classification codes",
              std::nullopt, {"road", "boat", "handheld"})
      .option("imu",
              "IMU samples (imu.txt: t ax ay az gx gy gz) sent with the scans, each scan the"
              " samples since the one before; imu_calib.txt is read from beside it")
      .positionals(1, 1, "INPUT");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage()
              << "\nStreams a scan folder to the server; resumes a session after its last durable"
                 " scan. With several addresses (replicas of one service), a failed call goes on"
                 " at the next one, from the session's last durable scan.\n";
    return 0;
  }
  const double rate = parser.get_double("rate", 0.0);
  if (rate < 0.0) throw UsageError("--rate must be positive");
  const std::vector<std::string> addresses = server_addresses(parser);
  const double failover_s = parser.get_double("failover-s", 30.0);
  const double stall_s = parser.get_double("stall-s", 0.0);
  const io::ScanSequence sequence(parser.positional()[0]);
  const std::string map_name = parser.require("map");
  const std::string session_name = parser.get("session").value_or(sequence.name());
  client::RemoteSessionOptions session_options;
  session_options.profile = *parser.get("profile");
  session_options.segment = parser.get("segment").value_or("");
  std::optional<ImuFeed> imu;
  if (const auto imu_path = parser.get("imu")) {
    const std::string calib_path =
        (std::filesystem::path(*imu_path).parent_path() / "imu_calib.txt").string();
    imu.emplace(io::read_imu_file(*imu_path), io::read_imu_calib(calib_path));
    session_options.imu = imu->calib();
  }

  StreamTally tally;
  std::optional<std::size_t> first, end;
  std::size_t failovers = 0, at = 0;
  Json resumed = Json::array();
  const Clock::time_point t0 = Clock::now();
  Clock::time_point last_progress = t0;
  std::size_t acked_before = 0;
  for (;;) {
    client::ClientOptions options = client_options(parser);
    options.address = addresses[at];
    try {
      client::Client client(options);
      client.open_map(map_name);
      auto session = client.open_session(map_name, session_name, session_options);
      if (!first) {
        first = static_cast<std::size_t>(session->next_sequence());
        end = sequence.size();
        if (parser.has("max-scans")) {
          end = std::min(*end, *first + static_cast<std::size_t>(parser.get_int("max-scans", 0)));
        }
      } else {
        resumed.push_back({{"server", options.address}, {"from", session->next_sequence()}});
      }
      stream_once(*session, sequence, *end, rate, *first, t0, tally, stall_s,
                  imu ? &*imu : nullptr);
      break;
    } catch (const client::ClientError& e) {
      if (addresses.size() < 2 || !worth_failing_over(e.code())) throw;
      if (tally.poses.size() > acked_before) last_progress = Clock::now();  // it got somewhere
      acked_before = tally.poses.size();
      if (seconds(Clock::now() - last_progress) > failover_s) throw;
      const std::size_t next = (at + 1) % addresses.size();
      std::cerr << "stream: " << addresses[at] << ": " << e.what() << "; going on at "
                << addresses[next] << "\n";
      at = next;
      ++failovers;
      std::this_thread::sleep_for(std::chrono::milliseconds(failovers < 3 ? 50 : 500));
    }
  }
  if (rate <= 0.0) tally.behind_max = 0.0;
  if (const auto poses = parser.get("poses")) {
    eval::Trajectory acked_poses;
    for (const auto& [seq, pose] : tally.poses) acked_poses.poses.push_back(pose);
    eval::write_trajectory(*poses, acked_poses, eval::PoseFormat::kKitti);
  }
  Json j;
  j["scans"] = sequence.size();
  j["sent"] = tally.sent;
  j["acked"] = tally.poses.size();
  j["durable"] = tally.durable.size();
  j["refused"] = tally.refused;
  j["imu"] = imu.has_value();
  if (imu) {
    j["imu_frames"] = tally.imu_frames;
    j["imu_flagged_frames"] = tally.imu_flagged;
  }
  j["resumed_from"] = *first;
  j["ms_per_scan_median"] = percentile(tally.latency_ms, 0.5);
  j["ms_per_scan_p99"] = percentile(tally.latency_ms, 0.99);
  j["behind_max_s"] = tally.behind_max;
  j["session"] = session_name;
  j["ms_total"] = seconds(Clock::now() - t0) * 1000.0;
  if (addresses.size() > 1) {
    j["failovers"] = failovers;
    j["resumed"] = resumed;
    j["server"] = addresses[at];
  }
  if (parser.has("json")) {
    print_json(j);
  } else {
    std::printf("session %s: %zu scans acknowledged (%zu durable), %.1f ms median, %.1f ms p99\n",
                session_name.c_str(), tally.poses.size(), tally.durable.size(),
                j["ms_per_scan_median"].get<double>(), j["ms_per_scan_p99"].get<double>());
  }
  return 0;
}

int run_upload(const Args& args) {
  ArgParser parser("upload", "--server ADDR --map NAME INPUT [--session ID] [--json]");
  add_server_options(parser);
  parser.option("map", "the map (created when new)")
      .option("session", "session name (default: the input folder's name)")
      .choice("profile", "odometry profile: spinning or solid-state", std::string("spinning"),
              {"spinning", "solid-state"})
      .positionals(1, 1, "INPUT");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage()
              << "\nUploads a scan folder; a re-run resumes after the session's last durable"
                 " scan.\n";
    return 0;
  }
  const io::ScanSequence sequence(parser.positional()[0]);
  const std::string map_name = parser.require("map");
  const std::string session_name = parser.get("session").value_or(sequence.name());
  client::Client client(client_options(parser));
  client.open_map(map_name);
  client::RemoteSessionOptions session_options;
  session_options.profile = *parser.get("profile");
  const Clock::time_point t0 = Clock::now();
  const client::UploadOutcome outcome =
      client.upload(map_name, session_name, session_options, sequence.size(),
                    [&](std::size_t i) { return read_scan(sequence, i); });
  Json j;
  j["session"] = session_name;
  j["scans"] = sequence.size();
  j["sent"] = outcome.sent;
  j["acked"] = outcome.reply.session().last_durable_sequence() + 1;
  j["resumed_from"] = outcome.resumed_from;
  j["duplicates"] = outcome.reply.duplicates();
  j["keyframes"] = outcome.reply.session().keyframes();
  j["ms_total"] = seconds(Clock::now() - t0) * 1000.0;
  if (parser.has("json")) {
    print_json(j);
  } else {
    std::printf("session %s: sent %zu from %lld; %lld scans durable\n", session_name.c_str(),
                static_cast<std::size_t>(outcome.sent),
                static_cast<long long>(outcome.resumed_from),
                static_cast<long long>(j["acked"].get<std::int64_t>()));
  }
  return 0;
}

// A relative path from the server that stays inside the output folder.
std::filesystem::path safe_relative(const std::string& path) {
  const std::filesystem::path p(path);
  if (p.empty() || p.is_absolute()) throw InputError(path, "the server sent an absolute file path");
  for (const auto& part : p) {
    if (part == "..") throw InputError(path, "the server sent a path leaving the output folder");
  }
  return p;
}

int run_export(const Args& args) {
  ArgParser parser("export",
                   "--server ADDR --map NAME --format las|ply|pcd|drc|3dtiles --out PATH"
                   " [--frame map|enu|utm] [--json]");
  add_server_options(parser);
  parser.option("map", "the map")
      .option("format", "las, ply, pcd, drc or 3dtiles", std::string("las"))
      .choice("frame", "map (= enu) or utm", std::string("map"), {"map", "enu", "utm"})
      .option("out", "a file (las, ply, pcd) or a directory (drc, 3dtiles)");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage() << "\nExports a map held by the server.\n";
    return 0;
  }
  if (!parser.has("server")) {
    throw UsageError("export talks to a server: give --server (in-process: waymark map export)");
  }
  const std::string format = *parser.get("format");
  const std::filesystem::path out = parser.require("out");
  const bool directory = format == "drc" || format == "3dtiles";
  client::Client client(client_options(parser));
  std::ofstream file;
  std::uint64_t files = 0;
  const pb::ExportChunk totals = client.export_map(
      parser.require("map"), format, *parser.get("frame"), [&](const pb::ExportChunk& chunk) {
        if (!chunk.path().empty()) {
          std::filesystem::path target = out;
          if (directory) {
            target = out / safe_relative(chunk.path());
            std::filesystem::create_directories(target.parent_path());
          } else if (out.has_parent_path()) {
            std::filesystem::create_directories(out.parent_path());
          }
          file = std::ofstream(target, std::ios::binary | std::ios::trunc);
          if (!file) throw InputError(target.string(), "cannot open for writing");
          ++files;
        }
        if (!chunk.data().empty()) {
          if (!file.is_open()) throw InputError(out.string(), "the server sent data before a file");
          file.write(chunk.data().data(), static_cast<std::streamsize>(chunk.data().size()));
        }
        if (chunk.end_of_file()) {
          file.close();
          if (!file) throw InputError(out.string(), "write error");
        }
      });
  Json j;
  j["points"] = totals.points();
  j["bytes"] = totals.bytes();
  j["tiles"] = totals.tiles();
  j["files"] = files;
  j["out"] = out.string();
  if (parser.has("json")) {
    print_json(j);
  } else {
    std::printf("%llu points, %llu bytes in %s\n", static_cast<unsigned long long>(totals.points()),
                static_cast<unsigned long long>(totals.bytes()), out.string().c_str());
  }
  return 0;
}

int run_watch(const Args& args) {
  ArgParser parser("watch", "--server ADDR --map NAME [--events N] [--keyframes]");
  add_server_options(parser);
  parser.option("map", "the map")
      .integer("events", "stop after this many events (default: until interrupted)", std::nullopt,
               1, 1000000000)
      .flag("keyframes", "also report each committed keyframe");
  parser.parse(args);
  if (parser.help_requested()) {
    std::cout << parser.usage()
              << "\nPrints one JSON object per map event (JSON Lines): version, changed_tiles,"
                 " poses_updated.\n";
    return 0;
  }
  const long limit = parser.get_int("events", 0);
  if (limit < 0) throw UsageError("--events must be positive");
  client::Client client(client_options(parser));
  long seen = 0;
  client.watch(parser.require("map"), parser.has("keyframes"), [&](const pb::MapEvent& event) {
    Json j;
    j["version"] = event.version();
    Json tiles = Json::array();
    for (const pb::TileInfo& t : event.changed_tiles()) {
      tiles.push_back({{"x", t.key().x()},
                       {"y", t.key().y()},
                       {"z", t.key().z()},
                       {"level", t.key().level()},
                       {"version", t.version()}});
    }
    j["changed_tiles"] = tiles;
    Json poses = Json::array();
    for (const pb::PoseUpdate& p : event.poses_updated()) poses.push_back(p.keyframe_id());
    j["poses_updated"] = poses;
    if (event.has_keyframe()) {
      j["keyframe"] = {{"id", event.keyframe().keyframe_id()},
                       {"session_id", event.keyframe().session_id()},
                       {"sequence", event.keyframe().sequence()}};
    }
    std::cout << j.dump() << std::endl;
    ++seen;
    return limit == 0 || seen < limit;
  });
  return 0;
}

}  // namespace

int run_remote(const std::string& name, const Args& args) {
  if (name == "stream") return run_stream(args);
  if (name == "upload") return run_upload(args);
  if (name == "export") return run_export(args);
  if (name == "watch") return run_watch(args);
  throw UsageError("unknown command " + name);
}

}  // namespace waymark::cli
