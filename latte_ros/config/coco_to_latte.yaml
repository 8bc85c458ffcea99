# Model class -> annotation class. Names not listed are ignored. "@two_wheeler" marks a
# bicycle or motorbike: with a person over it the pair becomes one Cyclist, alone it is dropped.
# Both COCO spellings are listed (motorcycle / VOC-style motorbike).
person: Pedestrian
car: Car
truck: Truck
bus: Truck
train: Tram
bicycle: "@two_wheeler"
motorcycle: "@two_wheeler"
motorbike: "@two_wheeler"
# semantic models trained on the synthetic scene (scripts/train_synthetic_segmenter.py)
Car: Car
Van: Van
Truck: Truck
Pedestrian: Pedestrian
Cyclist: Cyclist
