<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS between containers (deploy/docker-compose.yml) and pods (deploy/k8s/): unicast
     only, since bridge and overlay networks usually drop multicast. Every process sends its
     participant announcements (SPDP) to the peers below; the replay service learns each
     actor's address from the announcement it receives and answers it directly, so the actors
     need only the replay service's name, and scaling the actors needs no change here.
     rpl-replay-dds is the replay container's network alias in docker-compose.yml and the
     headless Service of the replay pod in deploy/k8s/ (it resolves to the pod's own IP), so
     this one file serves both.
     ParticipantIndex auto gives each DDS participant on a host its own unicast port pair;
     a peer without a port is sent to the ports of participant indices 0..MaxAutoParticipantIndex.
     A name that does not resolve yet is skipped with a warning ("unknown address"): the
     compose file starts the actors once rpl-replay is healthy. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>50</MaxAutoParticipantIndex>
      <!-- Announcements every 5 s (default 30 s): a restarted replay service is found again
           quickly. -->
      <SPDPInterval>5s</SPDPInterval>
      <Peers>
        <Peer address="rpl-replay-dds"/>
      </Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
