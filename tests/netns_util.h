// A network namespace of its own for one process of a test, joined to the host namespace by a
// veth pair on a private /30, so that a test can cut that process off the network and heal it
// (`ip link set <veth> down` / `up` on the namespace's end) while everything else keeps
// running. Needs root and iproute2 (`ip netns`); `NetnsUnavailable()` says why not (the test
// then skips). Names carry the test process's pid, so that namespaces and links left by a
// crashed earlier run are found and removed (`RemoveStaleNamespaces`) without touching those of
// a run still going on.
#ifndef RPL_TESTS_NETNS_UTIL_H_
#define RPL_TESTS_NETNS_UTIL_H_

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "common/dds_loopback.h"

namespace rpl::testing_netns {

// Names: namespaces "rplf-<pid>-<index>", host-side veths "rplf<pid>h<index>", namespace-side
// "rplf<pid>n<index>" (at most 15 bytes: pids up to 7 digits, index one digit).
inline constexpr char kPrefix[] = "rplf";

// `ip` of iproute2, or "" when not installed.
inline std::string IpBinary() {
  for (const char* p : {"/usr/sbin/ip", "/sbin/ip", "/usr/bin/ip", "/bin/ip"}) {
    if (access(p, X_OK) == 0) return p;
  }
  return "";
}

// Runs `ip ARGS...` and returns its exit status and what it printed (stdout and stderr).
inline int RunIp(const std::vector<std::string>& args, std::string* output = nullptr) {
  const std::string ip = IpBinary();
  if (ip.empty()) {
    if (output) *output = "iproute2's ip is not installed";
    return 127;
  }
  std::string cmd = ip;
  for (const std::string& a : args) absl::StrAppend(&cmd, " '", a, "'");  // our own names only
  absl::StrAppend(&cmd, " 2>&1");
  FILE* f = popen(cmd.c_str(), "r");
  if (f == nullptr) return 127;
  std::string out;
  char buf[512];
  while (size_t n = fread(buf, 1, sizeof buf, f)) out.append(buf, n);
  const int status = pclose(f);
  if (output) *output = out;
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128;
}

inline bool ProcessAlive(pid_t pid) { return kill(pid, 0) == 0 || errno == EPERM; }

// The pid in a name "rplf-<pid>-..." or "rplf<pid>h...", or -1.
inline pid_t PidInName(const std::string& name) {
  if (name.rfind(kPrefix, 0) != 0) return -1;
  size_t i = sizeof(kPrefix) - 1;
  if (i < name.size() && name[i] == '-') ++i;
  size_t j = i;
  while (j < name.size() && name[j] >= '0' && name[j] <= '9') ++j;
  int pid = -1;
  if (j == i || !absl::SimpleAtoi(name.substr(i, j - i), &pid)) return -1;
  return pid;
}

// Removes the namespaces and host-side links with our prefix whose test process is gone, and
// kills what that process left running inside them.
inline void RemoveStaleNamespaces() {
  std::string out;
  if (RunIp({"netns", "list"}, &out) == 0) {
    for (absl::string_view line : absl::StrSplit(out, '\n', absl::SkipEmpty())) {
      const std::string name(line.substr(0, line.find(' ')));
      const pid_t pid = PidInName(name);
      if (pid <= 0 || ProcessAlive(pid)) continue;
      // Processes the crashed run left inside (they would keep the namespace alive).
      std::string pids;
      RunIp({"netns", "pids", name}, &pids);
      for (absl::string_view p : absl::StrSplit(pids, '\n', absl::SkipEmpty())) {
        int orphan = 0;
        if (absl::SimpleAtoi(p, &orphan) && orphan > 1) kill(orphan, SIGKILL);
      }
      RunIp({"netns", "delete", name});
    }
  }
  if (RunIp({"-o", "link", "show"}, &out) == 0) {
    // "7: rplf123h0@if2: <...": the name is the second word, up to '@' or ':'.
    for (absl::string_view line : absl::StrSplit(out, '\n', absl::SkipEmpty())) {
      std::vector<std::string> words = absl::StrSplit(line, ' ', absl::SkipEmpty());
      if (words.size() < 2) continue;
      std::string name = words[1].substr(0, words[1].find_first_of("@:"));
      const pid_t pid = PidInName(name);
      if (pid > 0 && !ProcessAlive(pid)) RunIp({"link", "delete", name});
    }
  }
}

// Why a namespace cannot be made here ("" when it can): not root, no iproute2, or `ip netns
// add` fails (e.g. in a container without CAP_SYS_ADMIN).
inline std::string NetnsUnavailable() {
  if (geteuid() != 0) return "needs root (ip netns, veth links)";
  if (IpBinary().empty()) {
    return "iproute2 is not installed (`ip`; bash scripts/setup.sh installs it)";
  }
  const std::string probe = absl::StrCat(kPrefix, "-", getpid(), "-probe");
  std::string out;
  if (RunIp({"netns", "add", probe}, &out) != 0) return absl::StrCat("ip netns add fails: ", out);
  RunIp({"netns", "delete", probe});
  return "";
}

// The Cyclone DDS configuration of a process bound to `address`, reaching its peers by unicast
// at `peers` (the loopback configuration of common/dds_loopback.h on other addresses).
inline std::string DdsConfigOn(const std::string& address, const std::vector<std::string>& peers) {
  std::string peer_lines;
  for (const std::string& p : peers) absl::StrAppend(&peer_lines, "<Peer address=\"", p, "\"/>");
  return absl::StrCat(R"(<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces><NetworkInterface address=")", address, R"("/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>50</MaxAutoParticipantIndex>
      <Peers>)", peer_lines, R"(</Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
)");
}

// One namespace with a veth pair to the host: host end `host_address()`/30, namespace end
// `ns_address()`/30, lo up inside. Removed (links and namespace) by Remove() or the destructor;
// stop the processes inside first (a namespace lives on while a process is in it).
class IsolatedNamespace {
 public:
  IsolatedNamespace() = default;
  IsolatedNamespace(const IsolatedNamespace&) = delete;
  IsolatedNamespace& operator=(const IsolatedNamespace&) = delete;
  ~IsolatedNamespace() { Remove(); }

  // `index` 0..9 tells apart the namespaces of one test process; `salt` (e.g. a hash of the
  // test's name) picks the /30 in 10.213.0.0/16 with the pid, skipping one already in use.
  absl::Status Create(int index, size_t salt) {
    const pid_t pid = getpid();
    name_ = absl::StrCat(kPrefix, "-", pid, "-", index);
    host_if_ = absl::StrCat(kPrefix, pid, "h", index);
    ns_if_ = absl::StrCat(kPrefix, pid, "n", index);
    std::string out;
    for (size_t attempt = 0; attempt < 64; ++attempt) {
      const size_t block = (static_cast<size_t>(pid) * 131 + salt + index + attempt * 7) % 16384;
      const std::string base = absl::StrCat("10.213.", block / 64, ".");
      host_address_ = absl::StrCat(base, (block % 64) * 4 + 1);
      ns_address_ = absl::StrCat(base, (block % 64) * 4 + 2);
      RunIp({"-o", "addr", "show", "to", absl::StrCat(base, (block % 64) * 4, "/30")}, &out);
      std::string routes;
      RunIp({"route", "show", "match", host_address_}, &routes);
      if (out.empty() && routes.find("10.213.") == std::string::npos) break;
    }
    created_ = true;
    const std::vector<std::vector<std::string>> steps = {
        {"netns", "add", name_},
        {"link", "add", host_if_, "type", "veth", "peer", "name", ns_if_, "netns", name_},
        {"addr", "add", host_address_ + "/30", "dev", host_if_},
        {"link", "set", host_if_, "up"},
        {"-n", name_, "addr", "add", ns_address_ + "/30", "dev", ns_if_},
        {"-n", name_, "link", "set", ns_if_, "up"},
        {"-n", name_, "link", "set", "lo", "up"},
    };
    for (const auto& step : steps) {
      if (RunIp(step, &out) != 0) {
        return absl::InternalError(absl::StrCat("ip ", absl::StrJoin(step, " "), ": ", out));
      }
    }
    return absl::OkStatus();
  }

  const std::string& name() const { return name_; }
  const std::string& host_address() const { return host_address_; }
  const std::string& ns_address() const { return ns_address_; }
  const std::string& ns_interface() const { return ns_if_; }

  // Words that run a program inside the namespace with `env` set: `ip netns exec NAME env
  // K=V ...` (ip and env exec the program: its pid is the launcher's).
  std::vector<std::string> Launcher(const std::vector<std::string>& env) const {
    std::vector<std::string> words = {IpBinary(), "netns", "exec", name_, "/usr/bin/env"};
    for (const std::string& e : env) words.push_back(e);
    return words;
  }

  // The cut: the namespace's end of the veth goes down (nothing passes either way; the host
  // end loses its carrier, the host's own addresses and routes stay). Heal: up again.
  absl::Status Cut() { return SetLink("down"); }
  absl::Status Heal() { return SetLink("up"); }

  // Deletes the host end (which deletes the pair) and the namespace; idempotent.
  void Remove() {
    if (!created_) return;
    created_ = false;
    RunIp({"link", "delete", host_if_});
    RunIp({"netns", "delete", name_});
  }

 private:
  absl::Status SetLink(const std::string& state) {
    std::string out;
    if (RunIp({"-n", name_, "link", "set", ns_if_, state}, &out) != 0) {
      return absl::InternalError(absl::StrCat("ip -n ", name_, " link set ", ns_if_, " ", state,
                                              ": ", out));
    }
    return absl::OkStatus();
  }

  bool created_ = false;
  std::string name_, host_if_, ns_if_, host_address_, ns_address_;
};

}  // namespace rpl::testing_netns

#endif  // RPL_TESTS_NETNS_UTIL_H_
