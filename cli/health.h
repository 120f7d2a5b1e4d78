// `rpl health`: a probe for container and pod health checks (Docker HEALTHCHECK, Kubernetes
// exec probes), with nothing but the rpl binary in the image.
//   --grpc HOST:PORT     grpc.health.v1.Health/Check: OK when the status is SERVING; with
//                        --tls-ca/--tls-cert/--tls-key over mutual TLS (a client certificate
//                        of the fleet CA, e.g. the dev-mode operator.crt).
//   --metrics HOST:PORT  HTTP GET /metrics: OK on a 200 response.
#ifndef RPL_CLI_HEALTH_H_
#define RPL_CLI_HEALTH_H_

#include <string>

#include "absl/status/status.h"
#include "absl/time/time.h"
#include "common/tls.h"

namespace rpl::cli {

// OK when the gRPC server at `address` reports SERVING for `service` ("" = the whole server);
// Unavailable when it cannot be reached in `timeout` or reports another status; a bad TLS file:
// its error. `tls`: the channel's credentials (default plaintext).
absl::Status CheckGrpcHealth(const std::string& address, const std::string& service,
                             absl::Duration timeout, const TlsConfig& tls = {});

// OK when GET http://ADDRESS/metrics answers 200 within `timeout`; Unavailable otherwise,
// InvalidArgument when `address` is not host:port.
absl::Status CheckMetricsEndpoint(const std::string& address, absl::Duration timeout);

}  // namespace rpl::cli

#endif  // RPL_CLI_HEALTH_H_
