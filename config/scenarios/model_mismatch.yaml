# Model mismatch: the controller's and the estimators' nominal m = 50 kg and
# c = 250 kg/m are what the paper gives, but the vehicle heaves with 30 % more
# inertia (added mass of the water moved with it, which a dry mass leaves
# out) and 30 % less drag (the drag coefficient identified at another speed):
# the plant's m = 65 kg, c = 175 kg/m.
/**:
  ros__parameters:
    plant_mass_scale: 1.3
    plant_drag_scale: 0.7
