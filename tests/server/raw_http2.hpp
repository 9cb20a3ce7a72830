#pragma once
// A deliberately misbehaving gRPC client for the wire tests: HTTP/2 written
// by hand over a TCP socket to 127.0.0.1, so that a test can do what no real
// client library would (declare a 2 GiB message, stop in the middle of one,
// never open its receive window). It speaks just enough HTTP/2: the client
// preface, SETTINGS (acknowledging the server's), HEADERS with literal HPACK
// fields, DATA within the server's flow-control windows, and a reader thread
// that records every frame the server sends.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <map>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <vector>

namespace waymark::test {

class RawHttp2 {
 public:
  enum FrameType : std::uint8_t {
    kData = 0,
    kHeaders = 1,
    kRstStream = 3,
    kSettings = 4,
    kPing = 6,
    kGoAway = 7,
    kWindowUpdate = 8,
  };
  static constexpr std::uint8_t kEndStream = 0x1, kAck = 0x1, kEndHeaders = 0x4;
  static constexpr std::uint16_t kSettingsInitialWindowSize = 0x4;

  struct Frame {
    std::uint8_t type = 0, flags = 0;
    std::uint32_t stream = 0;
    std::string payload;
  };

  // Connects and sends the preface and our SETTINGS (e.g. an initial window
  // of 0: the server may send no DATA until we say so, as a client that
  // never reads).
  RawHttp2(int port, std::vector<std::pair<std::uint16_t, std::uint32_t>> settings = {}) {
    fd_ = socket(AF_INET, SOCK_STREAM, 0);
    if (fd_ < 0) throw std::runtime_error("socket failed");
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_port = htons(static_cast<std::uint16_t>(port));
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (connect(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0) {
      close(fd_);
      throw std::runtime_error("cannot connect to 127.0.0.1:" + std::to_string(port));
    }
    const int one = 1;
    setsockopt(fd_, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    write_all("PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n");
    std::string body;
    for (const auto& [id, value] : settings) {
      put_u16(body, id);
      put_u32(body, value);
    }
    send_frame(kSettings, 0, 0, body);
    reader_ = std::thread([this] { read_loop(); });
  }

  ~RawHttp2() {
    stop_ = true;
    shutdown(fd_, SHUT_RDWR);
    if (reader_.joinable()) reader_.join();
    close(fd_);
  }
  RawHttp2(const RawHttp2&) = delete;
  RawHttp2& operator=(const RawHttp2&) = delete;

  // A POST to `path` (e.g. "/waymark.v1.MapService/StreamScans") on a new
  // stream; returns the stream's id.
  std::uint32_t start_call(const std::string& path, const std::string& key) {
    const std::uint32_t stream = next_stream_;
    next_stream_ += 2;
    std::string block;
    for (const auto& [name, value] :
         std::vector<std::pair<std::string, std::string>>{{":method", "POST"},
                                                          {":scheme", "http"},
                                                          {":path", path},
                                                          {":authority", "127.0.0.1"},
                                                          {"content-type", "application/grpc"},
                                                          {"te", "trailers"},
                                                          {"authorization", "Bearer " + key}}) {
      block += '\0';  // literal header field without indexing, new name
      put_hpack_string(block, name);
      put_hpack_string(block, value);
    }
    send_frame(kHeaders, kEndHeaders, stream, block);
    return stream;
  }

  // The 5-byte gRPC message prefix: not compressed, `length` bytes follow.
  static std::string grpc_prefix(std::uint32_t length) {
    std::string prefix(1, '\0');
    put_u32(prefix, length);
    return prefix;
  }
  static std::string grpc_message(const std::string& bytes) {
    return grpc_prefix(static_cast<std::uint32_t>(bytes.size())) + bytes;
  }

  // Sends `bytes` on a stream as DATA frames, waiting (at most `timeout`)
  // for the server's flow-control windows; the count of bytes sent.
  std::size_t send_data(std::uint32_t stream, const std::string& bytes, bool end_stream,
                        std::chrono::milliseconds timeout = std::chrono::seconds(5)) {
    const auto give_up = std::chrono::steady_clock::now() + timeout;
    std::size_t sent = 0;
    while (sent < bytes.size()) {
      std::size_t chunk = std::min<std::size_t>(bytes.size() - sent, 16384);
      {
        std::unique_lock lock(mutex_);
        if (!changed_.wait_until(
                lock, give_up,
                [&] { return stop_ || (connection_window_ > 0 && stream_window(stream) > 0); }) ||
            stop_) {
          return sent;
        }
        chunk = std::min<std::size_t>(
            chunk, static_cast<std::size_t>(std::min(connection_window_, stream_window(stream))));
        connection_window_ -= static_cast<std::int64_t>(chunk);
        sent_on_[stream] += static_cast<std::int64_t>(chunk);
      }
      const bool last = end_stream && sent + chunk == bytes.size();
      if (!send_frame(kData, last ? kEndStream : 0, stream, bytes.substr(sent, chunk))) {
        return sent;
      }
      sent += chunk;
    }
    if (bytes.empty() && end_stream) send_frame(kData, kEndStream, stream, "");
    return sent;
  }

  // Opens our receive window on a stream (and the connection) by `bytes`.
  void grant(std::uint32_t stream, std::uint32_t bytes) {
    std::string body;
    put_u32(body, bytes);
    send_frame(kWindowUpdate, 0, 0, body);
    send_frame(kWindowUpdate, 0, stream, body);
  }

  // Waits until the server ended the stream (trailers with END_STREAM or
  // RST_STREAM) or closed the connection; false on a time-out.
  bool wait_stream_end(std::uint32_t stream, std::chrono::milliseconds timeout) {
    std::unique_lock lock(mutex_);
    return changed_.wait_for(lock, timeout, [&] { return closed_ || ended(stream); });
  }

  // The grpc-status the server sent in the stream's trailers, -1 if none
  // (gRPC sends plain, not Huffman-coded, literals for these fields).
  int grpc_status(std::uint32_t stream) const {
    const std::string field = header_value(stream, "grpc-status");
    return field.empty() ? -1 : std::stoi(field);
  }
  std::string grpc_message_of(std::uint32_t stream) const {
    return header_value(stream, "grpc-message");
  }
  bool reset(std::uint32_t stream) const {
    const std::lock_guard lock(mutex_);
    for (const Frame& f : frames_) {
      if (f.type == kRstStream && f.stream == stream) return true;
    }
    return false;
  }
  std::size_t data_bytes_received(std::uint32_t stream) const {
    const std::lock_guard lock(mutex_);
    std::size_t n = 0;
    for (const Frame& f : frames_)
      n += f.type == kData && f.stream == stream ? f.payload.size() : 0;
    return n;
  }
  bool connection_closed() const {
    const std::lock_guard lock(mutex_);
    return closed_;
  }

 private:
  static void put_u16(std::string& out, std::uint16_t v) {
    out += static_cast<char>(v >> 8);
    out += static_cast<char>(v & 0xff);
  }
  static void put_u32(std::string& out, std::uint32_t v) {
    for (int shift = 24; shift >= 0; shift -= 8) out += static_cast<char>((v >> shift) & 0xff);
  }
  // An HPACK string literal, not Huffman-coded: a 7-bit-prefix length.
  static void put_hpack_string(std::string& out, const std::string& s) {
    std::size_t n = s.size();
    if (n < 127) {
      out += static_cast<char>(n);
    } else {
      out += static_cast<char>(127);
      n -= 127;
      while (n >= 128) {
        out += static_cast<char>((n & 0x7f) | 0x80);
        n >>= 7;
      }
      out += static_cast<char>(n);
    }
    out += s;
  }

  bool write_all(const std::string& bytes) {
    const std::lock_guard lock(write_mutex_);
    std::size_t done = 0;
    while (done < bytes.size()) {
      const ssize_t n = ::send(fd_, bytes.data() + done, bytes.size() - done, MSG_NOSIGNAL);
      if (n <= 0) return false;
      done += static_cast<std::size_t>(n);
    }
    return true;
  }

  bool send_frame(std::uint8_t type, std::uint8_t flags, std::uint32_t stream,
                  const std::string& payload) {
    std::string frame;
    const auto length = static_cast<std::uint32_t>(payload.size());
    frame += static_cast<char>((length >> 16) & 0xff);
    frame += static_cast<char>((length >> 8) & 0xff);
    frame += static_cast<char>(length & 0xff);
    frame += static_cast<char>(type);
    frame += static_cast<char>(flags);
    put_u32(frame, stream & 0x7fffffffu);
    return write_all(frame + payload);
  }

  bool read_exact(std::string& out, std::size_t n) {
    out.resize(n);
    std::size_t done = 0;
    while (done < n) {
      const ssize_t got = recv(fd_, out.data() + done, n - done, 0);
      if (got <= 0) return false;
      done += static_cast<std::size_t>(got);
    }
    return true;
  }

  static std::uint32_t u32(const std::string& s, std::size_t at) {
    std::uint32_t v = 0;
    for (std::size_t i = 0; i < 4; ++i) v = (v << 8) | static_cast<unsigned char>(s[at + i]);
    return v;
  }

  void read_loop() {
    std::string header, payload;
    while (!stop_ && read_exact(header, 9)) {
      Frame f;
      const std::size_t length =
          (static_cast<std::size_t>(static_cast<unsigned char>(header[0])) << 16) |
          (static_cast<std::size_t>(static_cast<unsigned char>(header[1])) << 8) |
          static_cast<unsigned char>(header[2]);
      f.type = static_cast<std::uint8_t>(header[3]);
      f.flags = static_cast<std::uint8_t>(header[4]);
      f.stream = u32(header, 5) & 0x7fffffffu;
      if (!read_exact(f.payload, length)) break;
      if (f.type == kSettings && (f.flags & kAck) == 0) {
        for (std::size_t i = 0; i + 6 <= f.payload.size(); i += 6) {
          const auto id =
              static_cast<std::uint16_t>((static_cast<unsigned char>(f.payload[i]) << 8) |
                                         static_cast<unsigned char>(f.payload[i + 1]));
          if (id == kSettingsInitialWindowSize) {
            const std::lock_guard lock(mutex_);
            initial_stream_window_ = u32(f.payload, i + 2);
          }
        }
        send_frame(kSettings, kAck, 0, "");
      } else if (f.type == kPing && (f.flags & kAck) == 0) {
        send_frame(kPing, kAck, 0, f.payload);
      } else if (f.type == kWindowUpdate && f.payload.size() == 4) {
        const std::lock_guard lock(mutex_);
        const std::int64_t more = u32(f.payload, 0) & 0x7fffffffu;
        if (f.stream == 0) {
          connection_window_ += more;
        } else {
          granted_[f.stream] += more;
        }
      }
      {
        const std::lock_guard lock(mutex_);
        frames_.push_back(std::move(f));
      }
      changed_.notify_all();
    }
    {
      const std::lock_guard lock(mutex_);
      closed_ = true;
    }
    changed_.notify_all();
  }

  // Under mutex_.
  std::int64_t stream_window(std::uint32_t stream) {
    return initial_stream_window_ + granted_[stream] - sent_on_[stream];
  }
  bool ended(std::uint32_t stream) const {
    for (const Frame& f : frames_) {
      if (f.stream != stream) continue;
      if (f.type == kRstStream) return true;
      if (f.type == kHeaders && (f.flags & kEndStream) != 0) return true;
    }
    return false;
  }
  // Finds "name" as a literal in the stream's header blocks and returns the
  // value that follows it (plain literals only).
  std::string header_value(std::uint32_t stream, const std::string& name) const {
    const std::lock_guard lock(mutex_);
    for (const Frame& f : frames_) {
      if (f.type != kHeaders || f.stream != stream) continue;
      const std::size_t at = f.payload.find(name);
      if (at == std::string::npos || at + name.size() >= f.payload.size()) continue;
      const auto length = static_cast<unsigned char>(f.payload[at + name.size()]);
      if ((length & 0x80) != 0 || length == 127) continue;  // Huffman or long: not ours to read
      return f.payload.substr(at + name.size() + 1, length);
    }
    return {};
  }

  int fd_ = -1;
  std::uint32_t next_stream_ = 1;
  std::atomic<bool> stop_{false};
  std::thread reader_;
  std::mutex write_mutex_;
  mutable std::mutex mutex_;
  std::condition_variable changed_;
  std::vector<Frame> frames_;
  bool closed_ = false;
  std::int64_t connection_window_ = 65535;
  std::int64_t initial_stream_window_ = 65535;
  std::map<std::uint32_t, std::int64_t> granted_, sent_on_;
};

}  // namespace waymark::test
