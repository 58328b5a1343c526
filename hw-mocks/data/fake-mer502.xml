<?xml version="1.0" encoding="utf-8"?>
<!-- GenICam description of a Daheng MER-502-79U3M POL stand-in, for the in-process
     libaravis fake device (hw-mocks/src/aravis_fake.rs). Every feature is bound to a
     register the fake camera implements (width 0x100, height 0x104, pixel format 0x128,
     exposure 0x120, frame period 0x138, trigger 0x300..0x30c) or to free fake memory
     (ReverseX/Y at 0x400/0x404, user id at 0xe8). The sensor is 2448x2048 like the
     IMX250MZR; pixel formats are the raw-mosaic ones stairsense reads. Exposure and gain
     use the pre-SFNC names (ExposureTimeAbs, GainRaw) on purpose: the driver must fall
     back to them, as it must on older firmware. -->
<RegisterDescription ModelName="MER502Fake" VendorName="stairsense" StandardNameSpace="None"
  SchemaMajorVersion="1" SchemaMinorVersion="0" SchemaSubMinorVersion="1"
  MajorVersion="1" MinorVersion="0" SubMinorVersion="0" ToolTip="MER-502 POL stand-in"
  ProductGuid="0" VersionGuid="0"
  xmlns="http://www.genicam.org/GenApi/Version_1_0"
  xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
  xsi:schemaLocation="http://www.genicam.org/GenApi/Version_1_0 GenApiSchema.xsd">
  <Category Name="Root" NameSpace="Standard">
    <pFeature>DeviceVendorName</pFeature>
    <pFeature>DeviceModelName</pFeature>
    <pFeature>DeviceManufacturerInfo</pFeature>
    <pFeature>DeviceFirmwareVersion</pFeature>
    <pFeature>DeviceSerialNumber</pFeature>
    <pFeature>DeviceUserID</pFeature>
    <pFeature>SensorWidth</pFeature>
    <pFeature>SensorHeight</pFeature>
    <pFeature>Width</pFeature>
    <pFeature>Height</pFeature>
    <pFeature>OffsetX</pFeature>
    <pFeature>OffsetY</pFeature>
    <pFeature>ReverseX</pFeature>
    <pFeature>ReverseY</pFeature>
    <pFeature>PixelFormat</pFeature>
    <pFeature>BinningHorizontal</pFeature>
    <pFeature>BinningVertical</pFeature>
    <pFeature>AcquisitionMode</pFeature>
    <pFeature>AcquisitionStart</pFeature>
    <pFeature>AcquisitionStop</pFeature>
    <pFeature>AcquisitionFrameRate</pFeature>
    <pFeature>TriggerSelector</pFeature>
    <pFeature>TriggerMode</pFeature>
    <pFeature>TriggerSource</pFeature>
    <pFeature>TriggerActivation</pFeature>
    <pFeature>TriggerSoftware</pFeature>
    <pFeature>ExposureTimeAbs</pFeature>
    <pFeature>GainRaw</pFeature>
    <pFeature>GainAuto</pFeature>
    <pFeature>PayloadSize</pFeature>
    <pFeature>TLParamsLocked</pFeature>
  </Category>
  <StringReg Name="DeviceVendorName" NameSpace="Standard">
    <Address>0x48</Address><Length>32</Length><AccessMode>RO</AccessMode><pPort>Device</pPort>
  </StringReg>
  <StringReg Name="DeviceModelName" NameSpace="Standard">
    <Address>0x68</Address><Length>32</Length><AccessMode>RO</AccessMode><pPort>Device</pPort>
  </StringReg>
  <StringReg Name="DeviceFirmwareVersion" NameSpace="Standard">
    <Address>0x88</Address><Length>32</Length><AccessMode>RO</AccessMode><pPort>Device</pPort>
  </StringReg>
  <StringReg Name="DeviceManufacturerInfo" NameSpace="Standard">
    <Address>0xa8</Address><Length>48</Length><AccessMode>RO</AccessMode><pPort>Device</pPort>
  </StringReg>
  <StringReg Name="DeviceSerialNumber" NameSpace="Standard">
    <Address>0xd8</Address><Length>16</Length><AccessMode>RO</AccessMode><pPort>Device</pPort>
  </StringReg>
  <StringReg Name="DeviceUserID" NameSpace="Standard">
    <Address>0xe8</Address><Length>16</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
  </StringReg>
  <Integer Name="SensorWidth" NameSpace="Standard"><Value>2448</Value><AccessMode>RO</AccessMode></Integer>
  <Integer Name="SensorHeight" NameSpace="Standard"><Value>2048</Value><AccessMode>RO</AccessMode></Integer>
  <Integer Name="Width" NameSpace="Standard">
    <pValue>WidthRegister</pValue><Min>2</Min><pMax>SensorWidth</pMax><Inc>2</Inc>
  </Integer>
  <IntReg Name="WidthRegister">
    <Address>0x100</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
    <Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <Integer Name="Height" NameSpace="Standard">
    <pValue>HeightRegister</pValue><Min>2</Min><pMax>SensorHeight</pMax><Inc>2</Inc>
  </Integer>
  <IntReg Name="HeightRegister">
    <Address>0x104</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
    <Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <Integer Name="OffsetX" NameSpace="Standard">
    <pValue>OffsetXRegister</pValue><Min>0</Min><pMax>SensorWidth</pMax><Inc>2</Inc>
  </Integer>
  <IntReg Name="OffsetXRegister">
    <Address>0x130</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
    <Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <Integer Name="OffsetY" NameSpace="Standard">
    <pValue>OffsetYRegister</pValue><Min>0</Min><pMax>SensorHeight</pMax><Inc>2</Inc>
  </Integer>
  <IntReg Name="OffsetYRegister">
    <Address>0x134</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
    <Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <Integer Name="BinningHorizontal" NameSpace="Standard">
    <pValue>BinningHorizontalRegister</pValue><Min>1</Min><Max>1</Max>
  </Integer>
  <IntReg Name="BinningHorizontalRegister">
    <Address>0x108</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
    <Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <Integer Name="BinningVertical" NameSpace="Standard">
    <pValue>BinningVerticalRegister</pValue><Min>1</Min><Max>1</Max>
  </Integer>
  <IntReg Name="BinningVerticalRegister">
    <Address>0x10c</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
    <Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <Boolean Name="ReverseX" NameSpace="Standard">
    <pValue>ReverseXRegister</pValue><OnValue>1</OnValue><OffValue>0</OffValue>
  </Boolean>
  <IntReg Name="ReverseXRegister">
    <Address>0x400</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
    <Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <Boolean Name="ReverseY" NameSpace="Standard">
    <pValue>ReverseYRegister</pValue><OnValue>1</OnValue><OffValue>0</OffValue>
  </Boolean>
  <IntReg Name="ReverseYRegister">
    <Address>0x404</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
    <Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <Enumeration Name="PixelFormat" NameSpace="Standard">
    <EnumEntry Name="Mono8" NameSpace="Standard"><Value>17301505</Value></EnumEntry>
    <EnumEntry Name="Mono12" NameSpace="Standard"><Value>17825797</Value></EnumEntry>
    <EnumEntry Name="Mono12p" NameSpace="Standard"><Value>17563719</Value></EnumEntry>
    <pValue>PixelFormatRegister</pValue>
  </Enumeration>
  <IntReg Name="PixelFormatRegister">
    <Address>0x128</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
    <Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <Command Name="AcquisitionStart" NameSpace="Standard">
    <pValue>AcquisitionCommandRegister</pValue><CommandValue>1</CommandValue>
  </Command>
  <Command Name="AcquisitionStop" NameSpace="Standard">
    <pValue>AcquisitionCommandRegister</pValue><CommandValue>0</CommandValue>
  </Command>
  <IntReg Name="AcquisitionCommandRegister">
    <Address>0x124</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
    <Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <Enumeration Name="AcquisitionMode" NameSpace="Standard">
    <EnumEntry Name="Continuous" NameSpace="Standard"><Value>1</Value></EnumEntry>
    <EnumEntry Name="SingleFrame" NameSpace="Standard"><Value>2</Value></EnumEntry>
    <EnumEntry Name="MultiFrame" NameSpace="Standard"><Value>3</Value></EnumEntry>
    <pValue>AcquisitionModeRegister</pValue>
  </Enumeration>
  <IntReg Name="AcquisitionModeRegister">
    <Address>0x12c</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
    <Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <Float Name="AcquisitionFrameRate" NameSpace="Standard">
    <pValue>AcquisitionFrameRateConverter</pValue>
  </Float>
  <Converter Name="AcquisitionFrameRateConverter">
    <FormulaTo>(1000000 / FROM)</FormulaTo><FormulaFrom>(1000000 / TO)</FormulaFrom>
    <pValue>AcquisitionFramePeriod</pValue>
  </Converter>
  <Integer Name="AcquisitionFramePeriod" NameSpace="Custom">
    <pValue>AcquisitionFramePeriodRegister</pValue><Min>1000</Min><Max>10000000</Max>
  </Integer>
  <IntReg Name="AcquisitionFramePeriodRegister">
    <Address>0x138</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
    <Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <Enumeration Name="TriggerSelector" NameSpace="Standard">
    <EnumEntry Name="FrameStart" NameSpace="Standard"><Value>0</Value></EnumEntry>
    <pValue>TriggerSelectorInteger</pValue>
  </Enumeration>
  <Integer Name="TriggerSelectorInteger"><Value>0</Value></Integer>
  <Enumeration Name="TriggerMode" NameSpace="Standard">
    <EnumEntry Name="Off" NameSpace="Standard"><Value>0</Value></EnumEntry>
    <EnumEntry Name="On" NameSpace="Standard"><Value>1</Value></EnumEntry>
    <pValue>TriggerModeRegister</pValue>
  </Enumeration>
  <IntReg Name="TriggerModeRegister">
    <Address>0x300</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
    <Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <Enumeration Name="TriggerSource" NameSpace="Standard">
    <EnumEntry Name="Line0" NameSpace="Standard"><Value>0</Value></EnumEntry>
    <EnumEntry Name="Software" NameSpace="Standard"><Value>1</Value></EnumEntry>
    <EnumEntry Name="Line2" NameSpace="Standard"><Value>2</Value></EnumEntry>
    <EnumEntry Name="Line3" NameSpace="Standard"><Value>3</Value></EnumEntry>
    <pValue>TriggerSourceRegister</pValue>
  </Enumeration>
  <IntReg Name="TriggerSourceRegister">
    <Address>0x304</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
    <Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <Enumeration Name="TriggerActivation" NameSpace="Standard">
    <EnumEntry Name="RisingEdge" NameSpace="Standard"><Value>0</Value></EnumEntry>
    <pValue>TriggerActivationRegister</pValue>
  </Enumeration>
  <IntReg Name="TriggerActivationRegister">
    <Address>0x308</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
    <Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <Command Name="TriggerSoftware" NameSpace="Standard">
    <pValue>TriggerSoftwareRegister</pValue><CommandValue>1</CommandValue>
  </Command>
  <IntReg Name="TriggerSoftwareRegister">
    <Address>0x30c</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
    <Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <Float Name="ExposureTimeAbs" NameSpace="Standard">
    <pValue>ExposureTimeAbsConverter</pValue><Min>10.0</Min><Max>10000000.0</Max>
  </Float>
  <Converter Name="ExposureTimeAbsConverter">
    <FormulaTo>FROM</FormulaTo><FormulaFrom>TO</FormulaFrom>
    <pValue>ExposureTimeAbsRegister</pValue>
  </Converter>
  <IntReg Name="ExposureTimeAbsRegister">
    <Address>0x120</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
    <Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <Integer Name="GainRaw" NameSpace="Standard">
    <pValue>GainRawRegister</pValue><Min>0</Min><Max>24</Max>
  </Integer>
  <IntReg Name="GainRawRegister">
    <Address>0x110</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
    <Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <Enumeration Name="GainAuto" NameSpace="Standard">
    <EnumEntry Name="Off" NameSpace="Standard"><Value>1</Value></EnumEntry>
    <EnumEntry Name="Once" NameSpace="Standard"><Value>3</Value></EnumEntry>
    <EnumEntry Name="Continuous" NameSpace="Standard"><Value>2</Value></EnumEntry>
    <pValue>GainAutoRegister</pValue>
  </Enumeration>
  <IntReg Name="GainAutoRegister">
    <Address>0x114</Address><Length>4</Length><AccessMode>RW</AccessMode><pPort>Device</pPort>
    <Sign>Unsigned</Sign><Endianess>BigEndian</Endianess>
  </IntReg>
  <IntSwissKnife Name="PayloadSize" NameSpace="Standard">
    <pVariable Name="WIDTH">Width</pVariable><pVariable Name="HEIGHT">Height</pVariable>
    <pVariable Name="PIXELFORMAT">PixelFormat</pVariable>
    <Formula>WIDTH * HEIGHT * ((PIXELFORMAT&gt;&gt;16)&amp;0xFF) / 8</Formula>
  </IntSwissKnife>
  <Integer Name="TLParamsLocked"><Value>0</Value><Min>0</Min><Max>1</Max></Integer>
  <Port Name="Device" NameSpace="Standard"></Port>
</RegisterDescription>
