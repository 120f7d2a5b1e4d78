#include "cli/health.h"

#include <netdb.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "grpcpp/grpcpp.h"
#include "grpcpp/impl/client_unary_call.h"
#include "grpcpp/impl/rpc_method.h"

namespace rpl::cli {
namespace {

grpc::ByteBuffer ToBuffer(const std::string& bytes) {
  grpc::Slice slice(bytes);
  return grpc::ByteBuffer(&slice, 1);
}

std::string FromBuffer(const grpc::ByteBuffer& buffer) {
  std::vector<grpc::Slice> slices;
  if (!buffer.Dump(&slices).ok()) return "";
  std::string out;
  for (const auto& s : slices) out.append(reinterpret_cast<const char*>(s.begin()), s.size());
  return out;
}

// Milliseconds left until `deadline`, at least 0.
int MsLeft(absl::Time deadline) {
  return static_cast<int>(std::max<int64_t>(0, absl::ToInt64Milliseconds(deadline - absl::Now())));
}

}  // namespace

absl::Status CheckGrpcHealth(const std::string& address, const std::string& service,
                             absl::Duration timeout, const TlsConfig& tls) {
  if (service.size() > 127) return absl::InvalidArgumentError("service name too long");
  absl::StatusOr<std::shared_ptr<grpc::Channel>> made = MakeChannel(address, tls);
  if (!made.ok()) return made.status();
  std::shared_ptr<grpc::Channel> channel = *std::move(made);
  grpc::ClientContext ctx;
  ctx.set_deadline(absl::ToChronoTime(absl::Now() + timeout));
  // grpc.health.v1.HealthCheckRequest { string service = 1; }, hand-encoded: Debian ships the
  // health service's server side in libgrpc++ but not its generated client stubs.
  const std::string request = std::string("\x0a", 1) + static_cast<char>(service.size()) + service;
  grpc::internal::RpcMethod method("/grpc.health.v1.Health/Check",
                                   grpc::internal::RpcMethod::NORMAL_RPC);
  grpc::ByteBuffer response;
  const grpc::Status s = grpc::internal::BlockingUnaryCall<grpc::ByteBuffer, grpc::ByteBuffer>(
      channel.get(), method, &ctx, ToBuffer(request), &response);
  if (!s.ok()) {
    return absl::UnavailableError(
        absl::StrCat(address, ": health check failed: ", s.error_message()));
  }
  // HealthCheckResponse { ServingStatus status = 1; }, SERVING = 1.
  const std::string body = FromBuffer(response);
  if (body != std::string("\x08\x01", 2)) {
    const int status = body.size() == 2 && body[0] == '\x08' ? body[1] : 0;  // 0: UNKNOWN
    return absl::UnavailableError(absl::StrCat(address, ": not serving (status ", status, ")"));
  }
  return absl::OkStatus();
}

absl::Status CheckMetricsEndpoint(const std::string& address, absl::Duration timeout) {
  const size_t colon = address.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == address.size()) {
    return absl::InvalidArgumentError(absl::StrCat("'", address, "' is not host:port"));
  }
  std::string host = address.substr(0, colon);
  if (host.size() > 2 && host.front() == '[' && host.back() == ']') {
    host = host.substr(1, host.size() - 2);
  }
  const std::string port = address.substr(colon + 1);
  const absl::Time deadline = absl::Now() + timeout;
  addrinfo hints{};
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* found = nullptr;
  if (int rc = getaddrinfo(host.c_str(), port.c_str(), &hints, &found); rc != 0) {
    return absl::UnavailableError(absl::StrCat(address, ": ", gai_strerror(rc)));
  }
  std::unique_ptr<addrinfo, decltype(&freeaddrinfo)> list(found, freeaddrinfo);
  std::string last_error = "no address";
  for (addrinfo* ai = found; ai != nullptr; ai = ai->ai_next) {
    const int fd =
        socket(ai->ai_family, ai->ai_socktype | SOCK_NONBLOCK | SOCK_CLOEXEC, ai->ai_protocol);
    if (fd < 0) continue;
    auto closer = [](const int* f) { close(*f); };
    std::unique_ptr<const int, decltype(closer)> guard(&fd, closer);
    if (connect(fd, ai->ai_addr, ai->ai_addrlen) != 0 && errno != EINPROGRESS) {
      last_error = std::strerror(errno);
      continue;
    }
    pollfd p{fd, POLLOUT, 0};
    if (poll(&p, 1, MsLeft(deadline)) != 1) {
      last_error = "connect timed out";
      continue;
    }
    int err = 0;
    socklen_t len = sizeof err;
    getsockopt(fd, SOL_SOCKET, SO_ERROR, &err, &len);
    if (err != 0) {
      last_error = std::strerror(err);
      continue;
    }
    const std::string request =
        absl::StrCat("GET /metrics HTTP/1.0\r\nHost: ", address, "\r\nConnection: close\r\n\r\n");
    if (send(fd, request.data(), request.size(), MSG_NOSIGNAL) !=
        static_cast<ssize_t>(request.size())) {
      last_error = "send failed";
      continue;
    }
    // The status line is all that is needed: "HTTP/1.x 200 ...".
    std::string head;
    while (head.find("\r\n") == std::string::npos && head.size() < 256) {
      pollfd r{fd, POLLIN, 0};
      if (poll(&r, 1, MsLeft(deadline)) != 1) break;
      char buf[256];
      const ssize_t n = recv(fd, buf, sizeof buf, 0);
      if (n <= 0) break;
      head.append(buf, n);
    }
    const std::string line = head.substr(0, head.find("\r\n"));
    if (line.rfind("HTTP/1.", 0) == 0 && line.size() >= 12 && line.compare(9, 3, "200") == 0) {
      return absl::OkStatus();
    }
    return absl::UnavailableError(
        absl::StrCat(address, ": GET /metrics answered '", line.empty() ? "nothing" : line, "'"));
  }
  return absl::UnavailableError(absl::StrCat(address, ": ", last_error));
}

}  // namespace rpl::cli
