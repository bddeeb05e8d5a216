# safety=heading (default): the paper's heading filter psi_filter (rl.psi_filter, rl.psi_filter_step) stops the
# agent when the car turns too far from the raceline's heading.
name: heading
