site_name: PheroCom
site_description: Decentralised swarm-robotics coordination with virtual pheromone
docs_dir: docs
site_dir: site
nav:
  - Home: index.md
  - Architecture: architecture.md
  - Mass engine: mass.md
  - Swarm: swarm.md
  - Security: security.md
  - ViBIT rules: vibit.md
  - Wire format: wire.md
  - Radio models: radio.md
  - Viewer: viewer.md
  - Reproduction: reproduction.md
  - Cluster: cluster.md
  - Tuning: tune.md
  - Tests: tests.md
  - Data provenance: provenance.md
