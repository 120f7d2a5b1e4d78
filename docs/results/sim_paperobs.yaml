# The paper-faithful environment for rpl eval --config: the default plant with the paper's state.
observation: paper
