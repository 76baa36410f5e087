# Shared by every area_label backend (included through each option's defaults list).
# Area -> the BDDL rooms (inroom names) it covers; used to check labels against reference rooms.
taxonomy:
  kitchen: [kitchen]
  dining room: [dining_room]
  living room: [living_room, television_room, lobby]
  bathroom: [bathroom]
  bedroom: [bedroom, childs_room, guest_room]
  laundry room: [utility_room, laundry_room]
  storage room: [storage_room, closet, pantry_room]
  office: [home_office, office]
  garage: [garage]
  entrance: [entryway, entrance, porch]
  corridor: [corridor, hallway]
  playroom: [playroom, gym]
