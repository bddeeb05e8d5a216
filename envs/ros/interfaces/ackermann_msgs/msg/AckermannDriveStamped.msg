# A drive command with the time it was issued and its frame.
std_msgs/Header header
AckermannDrive drive
