# Generated households (gala_core/data/demo), written by the demo-data stage to data/demo.
# dataset=demo reads them; the stage runs whichever dataset is selected (about a second).
n: 360         # instances (normal / counterfactual pairs; an odd n ends on a normal one)
seed: 0        # same seed, same bytes; instance k does not depend on n
frames: true   # draw a floor-plan PNG per instance (PIL)
