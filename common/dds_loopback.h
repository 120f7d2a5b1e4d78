// The Cyclone DDS configuration of a fleet on one host (loopback only: no multicast, peers on
// 127.0.0.1, room for 50 participants; without MaxAutoParticipantIndex only 10 DDS processes
// fit on one host). Used by `rpl fleet up`, the benchmarks and the tests through
// CYCLONEDDS_URI.
#ifndef RPL_COMMON_DDS_LOOPBACK_H_
#define RPL_COMMON_DDS_LOOPBACK_H_

namespace rpl {

inline constexpr char kLoopbackDdsConfig[] = R"(<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces><NetworkInterface address="127.0.0.1"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>50</MaxAutoParticipantIndex>
      <Peers><Peer address="127.0.0.1"/></Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
)";

}  // namespace rpl

#endif  // RPL_COMMON_DDS_LOOPBACK_H_
